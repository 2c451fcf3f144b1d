"""Episode end rules (SPEC §7) on the tracker alone."""

from densesumo.config import ScenarioConfig
from densesumo.episode import EpisodeTracker


def run(tracker, steps):
    out = None
    for s in steps:
        out = tracker.update(min_distance_m=1.0, collision=False, deadend=False, offroad=False, jerk=0.0,
                             accel=0.0, **s)
        if out:
            break
    return out


def test_success_after_25_consecutive_steps_and_reset_on_leaving():
    t = EpisodeTracker(ScenarioConfig())
    t.reset(2.0)
    seq = [dict(in_target=False)] * 10 + [dict(in_target=True)] * 24 + [dict(in_target=False)] + \
        [dict(in_target=True)] * 25
    assert run(t, seq) == "success"
    assert t.merge_step == 11 and t.step == 10 + 24 + 1 + 25
    s = t.summary()
    assert s["time_to_merge"] == 11 * 0.2 and s["is_success"]


def test_timeout_only_if_never_merged_then_hard_cap():
    t = EpisodeTracker(ScenarioConfig())
    t.reset(2.0)
    assert run(t, [dict(in_target=False)] * 200) == "timeout" and t.step == 200 and t.truncated
    t.reset(2.0)
    # merged at step 190, then wobbles out and in: runs past 40 s until the 80 s cap
    seq = [dict(in_target=False)] * 189 + [dict(in_target=k % 20 != 0) for k in range(1, 400)]
    assert run(t, seq) == "timeout" and t.step == 400


def test_failures_win_over_success():
    t = EpisodeTracker(ScenarioConfig())
    t.reset(2.0)
    assert t.update(in_target=True, min_distance_m=0.0, collision=True, deadend=False, offroad=False,
                    jerk=0.0, accel=0.0) == "collision"
    assert t.terminated and t.merge_step is None


def test_alignment_rule_counts_only_aligned_steps():
    t = EpisodeTracker(ScenarioConfig(success_offset_m=0.5))
    t.reset(2.0)
    seq = [dict(in_target=True, aligned=False)] * 30 + [dict(in_target=True, aligned=True)] * 25
    assert run(t, seq) == "success"
    assert t.merge_step == 1 and t.step == 55
