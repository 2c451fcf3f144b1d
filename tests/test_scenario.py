import dataclasses

import numpy as np
import pytest

from densesumo.config import ScenarioConfig
from densesumo.drivers import desired_speed
from densesumo.geometry import circle_distance
from densesumo.net import load_geometry
from densesumo.scenario import delta_grid, sample_episode


@pytest.mark.parametrize("lanes, n", [(3, 60), (2, 60), (3, 15), (3, 100), (2, 3)])
def test_placement_follows_the_spec(lanes, n):
    cfg = ScenarioConfig(lanes=lanes, n_vehicles=n)
    road = load_geometry(lanes)
    for seed in range(20):
        ep = sample_episode(seed, cfg, road)
        e = ep.ego
        assert road.lane_of_y(e.y) == 0
        assert abs(e.y - road.lane_center_y[0]) <= 0.75 and abs(e.psi) <= 0.1
        assert 5.0 <= ep.deadend_distance_m <= 40.0
        # the authors' blocker centre s_D ahead of the ego's centre; the lane ends at its rear
        free = road.deadend_x - (e.x + 2.0)
        assert free == pytest.approx(ep.deadend_distance_m - 4.0) and 1.0 - 1e-9 <= free <= 36.0 + 1e-9
        assert 1.0 <= e.v <= 2.0 and e.a == 0.0 and e.delta == 0.0
        # lane-0 cars ahead of the ego stay, up to one slot spacing before the blocker's centre
        ahead0 = (ep.lane == 0) & (ep.x > e.x)
        assert np.all(ep.x[ahead0] + 2.0 <= road.deadend_x - cfg.gap_min_m + 1e-9)
        # the ego takes one of the front-most 11 slots of its lane: at most 10 of them are ahead of it
        assert ahead0.sum() <= cfg.ego_front_slots - 1
        assert len(ep.x) <= n - 1
        # nobody starts in a collision with the ego (lateral offsets are drawn again if so)
        lane_y = np.asarray(road.lane_center_y)[ep.lane] + ep.drivers.lat_offset_m
        if len(ep.x):
            d = circle_distance(e.x, e.y, e.psi, ep.x, lane_y, ep.drivers.lat_heading_rad)
            assert d.min() > 0.0
        assert np.all(np.abs(ep.drivers.lat_offset_m) <= 0.75) and np.all(np.abs(ep.drivers.lat_heading_rad) <= 0.1)
        # bumper gaps per lane within the range
        lo, hi = cfg.gap_range_m
        for k in range(lanes):
            xs = np.sort(ep.x[ep.lane == k])
            gaps = np.diff(xs) - 4.0
            assert np.all(gaps >= lo - 1e-9)
            if k > 0:
                assert np.all(gaps <= hi + 1e-9)


def test_several_target_lane_cars_start_ahead_of_the_ego():
    """docs/benchmark.md, "Scenario"/§13: the authors' placement has 5.7 target-lane cars ahead of the ego on
    average."""
    road = load_geometry(3)
    ahead = [np.sum((ep.lane == 1) & (ep.x > ep.ego.x))
             for ep in (sample_episode(s, ScenarioConfig(), road) for s in range(200))]
    assert 4.7 <= np.mean(ahead) <= 6.7


def test_driver_modes():
    road = load_geometry(3)
    coop = sample_episode(1, ScenarioConfig(drivers="cooperative"), road).drivers
    aggr = sample_episode(1, ScenarioConfig(drivers="aggressive"), road).drivers
    mixed = sample_episode(1, ScenarioConfig(drivers="mixed"), road).drivers
    assert np.all(coop.p_coop == 1) and np.all(aggr.p_coop == 0)
    assert 0 < mixed.p_coop.min() < mixed.p_coop.max() < 1
    assert np.all(np.abs(mixed.percept_m) <= 0.15)
    assert np.all((mixed.v_des >= 2) & (mixed.v_des <= 5))
    assert not mixed.stop_go.any()


@pytest.mark.parametrize("stop_and_go", [0.0, 0.5])
def test_driver_modes_are_paired(stop_and_go):
    """The same seed gives the same scene for every driver mode: only p_c differs."""
    road = load_geometry(3)
    for seed in range(10):
        eps = [sample_episode(seed, ScenarioConfig(drivers=m, stop_and_go=stop_and_go), road)
               for m in ("cooperative", "mixed", "aggressive")]
        a = eps[0]
        for b in eps[1:]:
            assert a.ego == b.ego and a.sumo_seed == b.sumo_seed and a.deadend_distance_m == b.deadend_distance_m
            for name in ("x", "lane", "speed", "spawn_x"):
                assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True)
            for f in dataclasses.fields(a.drivers):
                if f.name != "p_coop":
                    assert np.array_equal(getattr(a.drivers, f.name), getattr(b.drivers, f.name)), f.name
        assert not np.array_equal(eps[0].drivers.p_coop, eps[2].drivers.p_coop)


def test_stop_and_go_fraction_and_phase():
    road = load_geometry(3)
    d = sample_episode(3, ScenarioConfig(stop_and_go=0.5, n_vehicles=100), road).drivers
    assert 0.3 < d.stop_go.mean() < 0.7
    assert np.all((d.cycle_s >= 12.5) & (d.cycle_s <= 17.5)) and np.all((d.stop_s >= 7) & (d.stop_s <= 9))
    # the authors' drivers all start in their go phase (the default); a random phase is an option
    assert np.all(d.phase_s == 0.0)
    assert np.all(desired_speed(0.0, d.v_des, d.stop_go, d.cycle_s, d.stop_s, d.phase_s) == d.v_des)
    r = sample_episode(3, ScenarioConfig(stop_and_go=0.5, n_vehicles=100, stop_and_go_phase="random"), road).drivers
    assert np.all((r.phase_s >= 0) & (r.phase_s < r.cycle_s)) and r.phase_s.std() > 1.0
    assert np.array_equal(r.stop_go, d.stop_go)


def test_idm_parameters_in_authors_ranges():
    cfg = ScenarioConfig()
    d = sample_episode(0, cfg, load_geometry(3)).drivers
    delta = delta_grid(cfg)[d.delta_idx]
    assert np.all((delta >= 3.5) & (delta <= 4.5))
    for arr, (lo, hi) in ((d.headway_s, (1, 2)), (d.min_gap_m, (1, 3)), (d.accel, (2.5, 3.5)),
                          (d.decel, (1.5, 2.5))):
        assert np.all((arr >= lo) & (arr <= hi))


def test_same_seed_same_episode_and_seed_validation():
    cfg, road = ScenarioConfig(), load_geometry(3)
    a, b, c = (sample_episode(s, cfg, road) for s in (7, 7, 8))
    assert a.ego == b.ego and np.array_equal(a.x, b.x) and a.sumo_seed == b.sumo_seed
    assert not np.array_equal(a.x, c.x)
    with pytest.raises(ValueError, match="seed"):
        sample_episode(-1, cfg, road)


def test_the_refill_defect_of_version_3_spares_the_tables_seeds():
    """docs/fidelity.md, "Known defects": a refill spawn line past the approach end (cars stacked in the junction)
    occurs on the Fig. 4 grid's N = 15 seed 2000000046 but on none of the Tables' N = 60 evaluation (500) or
    validation (300) seeds, so the Tables' episodes do not have it."""
    from densesumo.scenario import refill_past_end
    from densesumo.seeds import EVAL_SEED_BASE, VALIDATION_SEED_BASE

    road = load_geometry(3)
    sparse = ScenarioConfig(n_vehicles=15, gap_min_m=4.0)
    assert refill_past_end(sample_episode(2_000_000_046, sparse, road), sparse, road)
    assert not refill_past_end(sample_episode(2_000_000_045, sparse, road), sparse, road)
    tables = ScenarioConfig(n_vehicles=60, gap_min_m=0.5)
    for base, n in ((EVAL_SEED_BASE, 500), (VALIDATION_SEED_BASE, 300)):
        assert not any(refill_past_end(sample_episode(base + k, tables, road), tables, road) for k in range(n))
