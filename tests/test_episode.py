"""Episode end rules (docs/benchmark.md, "Episode end and success rules") on the tracker alone."""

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


def _step(t, *, in_target=True, strict_ok=False, collision=False, md=1.0):
    return t.update(in_target=in_target, strict_ok=strict_ok, min_distance_m=md, collision=collision,
                    deadend=False, offroad=False, jerk=0.0, accel=0.0)


def test_every_rule_from_one_run_a_diagonal_park_is_paper_not_strict():
    """An ego parked across the line (centre in the target lane, never aligned): the paper rule succeeds at
    its 25th step, the strict rule never does; the run goes on to the cap (strict ends evaluation episodes)."""
    t = EpisodeTracker(ScenarioConfig(end_rule="strict"))
    t.reset(2.0)
    for _ in range(4):
        assert _step(t, in_target=False) is None
    out = None
    while out is None:
        out = _step(t, md=0.7 if t.step < 10 else 0.5 if t.step < 40 else 0.2)
    s = t.summary()
    assert out == "timeout" and t.step == t.cfg.max_steps
    assert s["paper_success"] and s["time_to_paper_success"] == (4 + 25) * 0.2
    assert not s["strict_success"] and not s["is_success"]
    assert s["authors_success"] and s["relaxed_success"] and s["time_to_merge"] == 5 * 0.2
    # M2 per rule: the paper's over its own episode (up to its success step), the strict over all of it
    assert s["min_distance_paper"] == 0.5 and s["min_distance"] == 0.2 and s["min_distance_merge"] == 0.7


def test_every_rule_from_one_run_a_late_alignment_is_strict_at_its_own_step():
    t = EpisodeTracker(ScenarioConfig(end_rule="strict"))
    t.reset(2.0)
    seq = [dict(in_target=True)] * 30 + [dict(in_target=True, strict_ok=True)] * 25
    outs = [_step(t, **s) for s in seq]
    assert outs[-1] == "success" and outs[:-1] == [None] * 54
    s = t.summary()
    assert s["strict_success"] and s["time_to_strict_success"] == 55 * 0.2 == s["time_to_success"]
    assert s["paper_success"] and s["time_to_paper_success"] == 25 * 0.2
    # the paper rule alone (training's end rule) would have ended the same episode at step 25
    t2 = EpisodeTracker(ScenarioConfig())
    t2.reset(2.0)
    assert [_step(t2, **s) for s in seq[:25]][-1] == "success" and not t2.summary()["strict_success"]


def test_a_failure_after_the_paper_rule_keeps_it_and_the_authors_scoring_needs_ten_steps_after_the_merge():
    t = EpisodeTracker(ScenarioConfig(end_rule="strict"))
    t.reset(2.0)
    for _ in range(26):
        _step(t)
    assert _step(t, collision=True) == "collision"
    s = t.summary()
    assert s["paper_success"] and not s["strict_success"] and s["authors_success"] and s["relaxed_success"]
    for crash_at, authors in ((12, False), (15, True)):  # merged at step 5: 10 more steps needed
        t.reset(2.0)
        for _ in range(4):
            _step(t, in_target=False)
        while t.step < crash_at - 1:
            _step(t)
        assert _step(t, collision=True) == "collision"
        s = t.summary()
        assert s["authors_success"] is authors and s["relaxed_success"] and not s["paper_success"]
    # and within the authors' 200-step episodes: a merge at step 195 cannot be scored
    t.reset(2.0)
    for _ in range(194):
        _step(t, in_target=False)
    for _ in range(30):
        _step(t)
    assert t.merge_step == 195 and t.summary()["paper_success"] and not t.summary()["authors_success"]
