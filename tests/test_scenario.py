import numpy as np
import pytest

from densesumo.config import ScenarioConfig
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
        assert road.deadend_x - (e.x + 2.0) == pytest.approx(ep.deadend_distance_m)
        assert 1.0 <= e.v <= 2.0 and e.a == 0.0 and e.delta == 0.0
        # nobody between the ego and the deadend
        assert not np.any((ep.lane == 0) & (ep.x > e.x))
        # the ego sits near the front: at most ego_front_slots - 1 slots are ahead of it
        assert np.sum(ep.x > e.x) <= cfg.ego_front_slots
        assert len(ep.x) <= n - 1
        # bumper gaps per lane within the range
        lo, hi = cfg.gap_range_m
        for k in range(lanes):
            xs = np.sort(ep.x[ep.lane == k])
            gaps = np.diff(xs) - 4.0
            assert np.all(gaps >= lo - 1e-9)
            if k > 0:
                assert np.all(gaps <= hi + 1e-9)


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


def test_stop_and_go_fraction_and_random_phase():
    road = load_geometry(3)
    d = sample_episode(3, ScenarioConfig(stop_and_go=0.5, n_vehicles=100), road).drivers
    assert 0.3 < d.stop_go.mean() < 0.7
    assert np.all((d.cycle_s >= 12.5) & (d.cycle_s <= 17.5)) and np.all((d.stop_s >= 7) & (d.stop_s <= 9))
    assert np.all((d.phase_s >= 0) & (d.phase_s < d.cycle_s)) and d.phase_s.std() > 1.0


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
