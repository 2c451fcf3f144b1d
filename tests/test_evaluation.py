"""Batch evaluation: rows, resume after a kill, a killed worker, Ray, the report."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from densesumo import BENCHMARK_VERSION
from densesumo.evaluation.experiments import Cell, custom, heatmap, paper_tables
from densesumo.evaluation.report import summarize, wilson
from densesumo.evaluation.runner import COLUMNS, plan_tasks, read_rows, run_local
from densesumo.seeds import EVAL_SEED_BASE, TRAIN_SEED_LIMIT, TUNING_SEED_BASE, eval_seeds

ARGS = ["--policies", "scripted", "random", "--experiment", "custom", "--experiments", "E1",
        "--drivers", "cooperative", "--n-vehicles", "15", "--episodes", "4", "--no-renders", "--quiet"]


def _sigint_as_from_a_terminal() -> None:
    # a test run started in the background (`cmd &` without job control, some `setsid nohup`) inherits SIGINT
    # ignored, and so would the command: Ctrl-C reaches a command started in a terminal's foreground
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def evaluate(out: Path, *extra: str, **popen):
    cmd = [sys.executable, "-m", "densesumo.cli", "evaluate", *ARGS, "--out", str(out), *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True, preexec_fn=_sigint_as_from_a_terminal, **popen)


def rows_without_wall(path: Path):
    return sorted(tuple((k, v) for k, v in r.items() if k != "wall_s") for r in read_rows(path))


def test_experiment_grids_and_seeds():
    assert len(paper_tables()) == 6 and len(heatmap()) == 60
    assert {c.stop_and_go for c in paper_tables()} == {0.0, 0.5}
    with pytest.raises(ValueError, match="drivers"):
        custom(["E1"], ["polite"], [60], [0.5])
    seeds = eval_seeds(100)
    assert seeds[0] == EVAL_SEED_BASE and len(set(seeds)) == 100
    assert TRAIN_SEED_LIMIT <= TUNING_SEED_BASE < EVAL_SEED_BASE


def test_wilson_interval():
    lo, hi = wilson(90, 100)
    assert lo == pytest.approx(0.826, abs=2e-3) and hi == pytest.approx(0.945, abs=2e-3)
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_rows(tmp_path):
    more = ("--workers", "2", "--episodes", "16", "--slots", "2")  # chunks of 8 episodes, 2 slots per SUMO
    full = tmp_path / "full"
    p = evaluate(full, *more)
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out
    expected = rows_without_wall(full / "episodes.csv")
    assert len(expected) == 32  # 2 policies × 1 cell × 16 seeds
    for name in ("summary.json", "report.md", "meta.json"):
        assert (full / name).is_file()

    part = tmp_path / "part"
    p = evaluate(part, *more)
    deadline = time.time() + 120
    while time.time() < deadline:
        # read without repairing: the run is appending to the file
        if len(read_rows(part / "episodes.csv", repair=False)) >= 3 if (part / "episodes.csv").exists() else False:
            break
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGKILL)  # the run and its workers, mid-way
    p.wait()
    n_before = len(read_rows(part / "episodes.csv", repair=False))
    assert 3 <= n_before < 32
    p = evaluate(part, *more)
    out, _ = p.communicate(timeout=300)
    assert p.returncode == 0, out
    assert f"{n_before} already in" in out
    assert rows_without_wall(part / "episodes.csv") == expected  # nothing lost, nothing twice


@pytest.mark.slow
def test_a_killed_worker_loses_only_its_episode(tmp_path):
    import multiprocessing as mp

    cell = Cell("E1", "cooperative", 15, 0.5)
    tasks = list(plan_tasks(["random"], [cell], eval_seeds(6)))
    rows, events = [], []

    def on_row(row):
        rows.append(row)
        if len(rows) == 1:
            victim = next(c for c in mp.active_children() if c.is_alive())
            os.kill(victim.pid, signal.SIGKILL)

    run_local(tasks, 2, on_row, on_event=events.append)
    keys = [(r["policy"], r["cell"], r["seed"]) for r in rows]
    assert sorted(keys) == sorted((t.policy, t.cell.id, t.seed) for t in tasks)
    assert len(keys) == len(set(keys))
    assert any("died" in e for e in events)


@pytest.mark.slow
def test_ray_backend_matches_local(tmp_path):
    pytest.importorskip("ray")
    local = tmp_path / "local"
    p = evaluate(local, "--workers", "2")
    assert p.wait(timeout=300) == 0
    ray_out = tmp_path / "ray"
    p = evaluate(ray_out, "--backend", "ray", "--workers", "2")
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out
    assert rows_without_wall(ray_out / "episodes.csv") == rows_without_wall(local / "episodes.csv")


def test_summary_and_torn_rows(tmp_path):
    path = tmp_path / "episodes.csv"
    base = {k: "" for k in COLUMNS}
    base.update(policy="p", experiment="E1", cell="E1/mixed/N60/gap0.5/L3", lanes="3", n_vehicles="60",
                drivers="mixed", stop_and_go="0.0", gap_min_m="0.5", steps="30", wall_s="0.1")
    rows = []
    for k, outcome in enumerate(["success", "success", "collision", "timeout"]):
        r = dict(base, seed=str(k), outcome=outcome, paper_success=str(outcome == "success"),
                 strict_success=str(outcome == "success" and k == 0), hard_brake=str(k == 2),
                 collision_class="ego_front" if outcome == "collision" else "",
                 ego_at_fault=str(outcome == "collision") if outcome == "collision" else "",
                 max_yield_decel="5.0" if k == 2 else "1.0", n_yielders=str(k),
                 relaxed_success=str(outcome != "timeout"), min_distance="0.5",
                 time_to_merge="10.0" if outcome == "success" else "",
                 time_to_success="14.8" if outcome == "success" else "")
        rows.append(r)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows(rows)
        f.write("p,E1,E1/mixed")  # a torn last line from a killed run
    got = read_rows(path)
    assert len(got) == 4 and path.read_text().endswith("\n")
    s = summarize(got)["p"]["E1/mixed/N60/gap0.5/L3"]
    assert s["n"] == 4 and s["success_rate"] == 0.25 and s["paper_success_rate"] == 0.5
    assert s["relaxed_success_rate"] == 0.75 and s["hard_brake_rate"] == 0.25 and s["yielders"]["mean"] == 1.5
    assert s["at_fault_collision_rate"] == 0.25 and s["collision_classes"]["ego_front"] == 0.25
    assert s["failures"]["collision"] == 0.25 and s["time_to_merge_s"]["mean"] == 10.0
    assert s["at_fault_winnable_rate"] is None  # no ceiling measured
    assert s["creep_rate"] == 0.0  # the collision is the ego's front into a moving car
    creep = [dict(r, collision_class="stopped_vehicle") if r["outcome"] == "collision" else r for r in got]
    assert summarize(creep)["p"]["E1/mixed/N60/gap0.5/L3"]["creep_rate"] == 0.25  # a standing car at step 30
    json.dumps(s)
    # the collision (seed 2) on a seed that even full braking from t = 0 cannot save, or on one it can
    for lost, want in (([2], 0.0), ([0, 3], 0.25)):
        c = summarize(got, {"E1/mixed/N60/gap0.5/L3": {"seeds": lost}})["p"]["E1/mixed/N60/gap0.5/L3"]
        assert c["at_fault_winnable_rate"] == want and c["at_fault_collision_rate"] == 0.25
        assert c["no_room_share"] is None and c["success_bound"] is None  # a file written before no_room
    # seed 2 collides at the start, seeds 2 and 3 have no room to merge: at most half the seeds are winnable
    c = summarize(got, {"E1/mixed/N60/gap0.5/L3": {"seeds": [2], "no_room": [2, 3]}})["p"]["E1/mixed/N60/gap0.5/L3"]
    assert c["dense_start_ceiling"] == 0.25 and c["no_room_share"] == 0.5 and c["success_bound"] == 0.5
    assert c["winnable_success_rate"] == 0.5  # seed 0 (strict) and seed 1 (not) are the winnable ones
    assert c["boxed_share"] is None and c["reachable_share"] is None  # a file written before boxed existed
    # seed 1 boxed in by the lane-0 queue: only seed 0 is reachable, and won
    boxed = {"seeds": [2], "no_room": [2, 3], "boxed_measured": [0, 1, 2, 3], "boxed": [1]}
    c = summarize(got, {"E1/mixed/N60/gap0.5/L3": boxed})["p"]["E1/mixed/N60/gap0.5/L3"]
    assert c["boxed_share"] == 0.25 and c["reachable_share"] == 0.25 and c["reachable_success_rate"] == 1.0
    assert c["success_bound"] == 0.5  # winnable does not change
    # boxed measured on some of the seeds only: not said
    part = summarize(got, {"E1/mixed/N60/gap0.5/L3": {**boxed, "boxed_measured": [0, 1]}})
    assert part["p"]["E1/mixed/N60/gap0.5/L3"]["reachable_share"] is None


def test_the_ceiling_of_a_folder_gains_the_seeds_without_room(tmp_path):
    """A ``ceiling.json`` written before ``no_room`` existed is measured again, its cells' seeds kept."""
    from densesumo.evaluation.cli import cell_ceilings

    cell = Cell("E1", "mixed", 60, 0.5)
    seeds = [1_800_000_000 + k for k in (0, 77, 96)]  # 77 and 96 start too close to the lane end to merge
    (tmp_path / "ceiling.json").write_text(json.dumps({cell.id: {"measured": seeds, "seeds": [1]}}))
    got = cell_ceilings(tmp_path, [cell], seeds, slots=3)[cell.id]
    assert got["measured"] == seeds and got["no_room"] == seeds[1:] and 1 in got["seeds"]
    assert json.loads((tmp_path / "ceiling.json").read_text())[cell.id] == got
    mtime = (tmp_path / "ceiling.json").stat().st_mtime_ns
    assert cell_ceilings(tmp_path, [cell], seeds[:2], slots=2)[cell.id] == got  # nothing new to measure
    assert (tmp_path / "ceiling.json").stat().st_mtime_ns == mtime


def test_the_ceiling_of_a_folder_gains_the_boxed_in_seeds(tmp_path):
    """A ``ceiling.json`` written before ``boxed`` existed gains the seeds boxed in by the lane-0 queue (two of
    these three validation seeds: ``tests/test_ceiling.py``), its ceiling not measured again."""
    from densesumo.evaluation.cli import cell_ceilings

    cell = Cell("E1", "mixed", 60, 0.5)
    seeds = [1_800_000_000, 1_800_000_208, 1_800_000_269]
    old = {"measured": seeds, "seeds": [], "no_room": []}  # (none of them collides or lacks room)
    (tmp_path / "ceiling.json").write_text(json.dumps({cell.id: old}))
    got = cell_ceilings(tmp_path, [cell], seeds, slots=3)[cell.id]
    assert got == {**old, "boxed_measured": seeds, "boxed": seeds[1:]}
    assert json.loads((tmp_path / "ceiling.json").read_text())[cell.id] == got


def test_an_older_file_is_widened_and_a_foreign_one_refused(tmp_path):
    from densesumo.evaluation.runner import ADDED_COLUMNS, IncompatibleResults

    old = [c for c in COLUMNS if c not in ADDED_COLUMNS]
    path = tmp_path / "episodes.csv"
    row = {k: "1" for k in old}
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, old)
        w.writeheader()
        w.writerow(row)
    got = read_rows(path, repair=False)
    assert got == [{**row, **{k: "" for k in ADDED_COLUMNS}}]
    assert path.read_text().splitlines()[0] == ",".join(old)  # a reader does not rewrite
    assert read_rows(path) == got and path.read_text().splitlines()[0] == ",".join(COLUMNS)  # widened, row kept
    foreign = tmp_path / "foreign.csv"
    foreign.write_text("a,b\n1,2\n")
    with pytest.raises(IncompatibleResults):
        read_rows(foreign)
    assert foreign.read_text() == "a,b\n1,2\n"


def test_a_folder_of_another_benchmark_version_is_refused_untouched(tmp_path):
    from densesumo.errors import UserError
    from densesumo.evaluation.cli import main

    out = tmp_path / "old"
    out.mkdir()
    meta = {"runs": [{"command": ["densesumo", "evaluate"], "git_commit": "ad252b1"}]}  # no version: version 1
    (out / "meta.json").write_text(json.dumps(meta))
    (out / "episodes.csv").write_text(",".join(COLUMNS) + "\n")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    args = ["--policies", "random", "--experiment", "custom", "--experiments", "E1", "--drivers", "mixed",
            "--n-vehicles", "20", "--gaps", "0.5", "--episodes", "1", "--workers", "1", "--no-renders", "--quiet",
            "--out", str(out)]
    with pytest.raises(UserError, match=f"benchmark version 1, this densesumo runs version {BENCHMARK_VERSION}"):
        main(args)
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"} == before  # the lock: see lock.py
    assert main([*args[:-1], str(tmp_path / "new")]) == 0  # a new folder is fine, and records its version
    runs = json.loads((tmp_path / "new" / "meta.json").read_text())["runs"]
    assert runs[-1]["benchmark_version"] == BENCHMARK_VERSION


def test_validation_seeds_for_model_selection_stay_in_their_own_folder(tmp_path):
    from densesumo.errors import UserError
    from densesumo.evaluation.cli import main
    from densesumo.seeds import VALIDATION_SEED_BASE

    out = tmp_path / "val"
    args = ["--policies", "random", "--experiment", "custom", "--experiments", "E1", "--drivers", "mixed",
            "--n-vehicles", "15", "--episodes", "2", "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]
    assert main([*args, "--seed-set", "validation"]) == 0
    rows = read_rows(out / "episodes.csv")
    assert sorted(int(r["seed"]) for r in rows) == [VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 1]
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"}
    with pytest.raises(UserError, match="holds episodes of the validation seeds, not the evaluation seeds"):
        main(args)  # the evaluation seeds into the validation folder: refused, nothing touched
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != ".lock"} == before


def test_a_resumed_folder_keeps_its_policies_in_the_order_first_named(tmp_path):
    from densesumo.evaluation.cli import main

    out = tmp_path / "res"
    args = ["--experiment", "custom", "--experiments", "E1", "--drivers", "mixed", "--n-vehicles", "15",
            "--episodes", "1", "--workers", "1", "--no-renders", "--quiet", "--out", str(out)]

    def rows_of_report() -> list[str]:
        table = (out / "report.md").read_text().split("## Every cell")[1].splitlines()[4:]
        return [line.split(" | ")[0].removeprefix("| ") for line in table if line.startswith("| ")]

    assert main(["--policies", "brake", "random", *args]) == 0
    assert rows_of_report() == ["brake", "random"]
    assert main(["--policies", "rule", "random", *args]) == 0  # one new policy, one played already
    assert rows_of_report() == ["brake", "random", "rule"]  # the new one after the folder's own
    assert list(json.loads((out / "summary.json").read_text())) == ["brake", "random", "rule"]


def test_seed_table_pools_training_seeds(tmp_path, capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import seed_table

    def cell(strict, paper):
        return {"success_rate": strict, "paper_success_rate": paper, "time_to_merge_s": {"mean": 8.0},
                "hard_brake_rate": 0.2, "at_fault_collision_rate": 0.1}

    summary = {p: {"E1/mixed/N60/gap0.5/L3": cell(s, s + 0.1), "E1/cooperative/N60/gap0.5/L3": cell(s, s)}
               for p, s in (("a", 0.5), ("b", 0.7), ("c", 0.6))}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert seed_table.main([str(tmp_path), "--group", "PPO=a,b,c", "--policy", "a"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| policy | E1 coop. | E1 mixed |"  # cells in the paper's order
    assert out[2] == "| PPO | **60 ± 10** (60 ± 10) | **60 ± 10** (70 ± 10) |"  # mean ± std (ddof 1)
    assert out[3] == "| a | **50** (50) | **50** (60) |"
    with pytest.raises(SystemExit, match="'d' is not in"):
        seed_table.main([str(tmp_path), "--policy", "d"])
    # a policy played in some cells only: – where it was not (in a group: where any member was not)
    summary["e"] = {"E2/mixed/N60/gap0.5/L3": cell(0.9, 0.9)}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert seed_table.main([str(tmp_path), "--group", "G=a,e", "--policy", "e", "--metric", "m1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| policy | E1 coop. | E1 mixed | E2 mixed |"
    assert out[2] == "| G | – | – | – |" and out[4] == "| e | – | – | **90** (90) |" and out[5].endswith("| 8.0 |")


def test_bench_ab_refuses_a_bad_base_or_sizes(capsys):
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import bench_ab

    with pytest.raises(SystemExit):
        bench_ab.main(["--base", "no-such-commit-anywhere"])
    assert "--base no-such-commit-anywhere" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench_ab.main(["--base", "HEAD", "--k", "16", "--steps", "8"])
    assert "need k ≥ 0, steps ≥ k" in capsys.readouterr().err


def _assert_batched_plays_as_single(specs: list[str], cell: Cell) -> None:
    """5 seeds of each spec on 3 slots (two slots start a second episode mid-run): the rows (wall time aside)
    are the single-env runner's."""
    tasks = list(plan_tasks(specs, [cell], eval_seeds(5)))

    def rows(slots):
        out = []
        run_local(tasks, 1, out.append, slots=slots)
        return sorted(tuple((k, str(v)) for k, v in r.items() if k != "wall_s") for r in out)

    single, batched = rows(1), rows(3)
    assert single == batched and len(single) == len(tasks)


@pytest.mark.slow
def test_the_batched_runner_plays_each_seed_as_the_single_env_runner():
    """K slots of one SUMO, one batched forward of the PPO actor per step: every row equals the single-env
    runner's (wall time aside), for a shared batched policy and for per-slot policies with state."""
    from densesumo.net import REPO_ROOT

    cell = Cell("E2", "mixed", 30, 0.5)
    specs = [f"ppo:{REPO_ROOT / 'models/paper-e1/model.zip'}", "rule", "shield:random"]
    _assert_batched_plays_as_single(specs, cell)


def _policies_with_memory(folder: Path) -> tuple[Path, Path]:
    """Two bare state-dict files whose memory matters: the shipped E1 policy given three frames with random
    weights on the older two, and a recurrent policy with a random LSTM."""
    import torch as th

    from densesumo.actor import load_state
    from densesumo.env import DenseMergeEnv
    from densesumo.observation import GRID_CHANNELS
    from densesumo.policies import RecurrentBetaPolicy, frames_of, recurrent_from, widen_history

    gen = th.Generator().manual_seed(0)
    state = load_state("models/paper-e1/model.zip")
    frames = widen_history(state, 3, frames_of(state))
    older = slice(0, 2 * GRID_CHANNELS)  # the older two frames' channels come first
    w = frames["pi_features_extractor.grid_net.0.weight"]
    w[:, older] = th.randn(w[:, older].shape, generator=gen, dtype=w.dtype) * 0.05
    env = DenseMergeEnv(n_vehicles=30)
    try:
        fresh = RecurrentBetaPolicy(env.observation_space, env.action_space, lambda _: 1e-4).state_dict()
    finally:
        env.close()
    recurrent = recurrent_from(state, {k: v.detach() for k, v in fresh.items()})
    for key in [k for k in recurrent if k.startswith("lstm_actor.")]:
        recurrent[key] = th.randn(recurrent[key].shape, generator=gen, dtype=recurrent[key].dtype) * 0.3
    paths = folder / "frames.pt", folder / "recurrent.pt"
    th.save(frames, paths[0])
    th.save(recurrent, paths[1])
    return paths


@pytest.mark.slow
def test_policies_with_memory_play_batched_as_alone_with_one_instance_for_all_slots(tmp_path):
    """A policy of three frames, a recurrent one and their ensemble act for all K slots in one forward pass, each
    slot's past kept apart and cleared when its next seed starts (5 seeds on 3 slots: two slots start a second
    episode mid-run): every row equals the single-env runner's."""
    from densesumo.evaluation.runner import BatchRunner

    frames, recurrent = _policies_with_memory(tmp_path)
    cell = Cell("E1", "mixed", 30, 0.5)
    specs = [f"ppo:{frames}", f"ppo:{recurrent}", f"ppo-ensemble:{frames}+{recurrent}"]
    _assert_batched_plays_as_single(specs, cell)
    runner = BatchRunner(slots=3)
    try:
        assert all(len(runner.policies(spec, 3)) == 1 for spec in specs)
    finally:
        runner.close()


def test_a_failure_during_the_repair_of_a_torn_file_loses_no_row(tmp_path, monkeypatch):
    """The repair of a torn last line writes a new file and renames it over the old one: a failure (or a kill)
    while it writes leaves the old file as it was, every row in it; the next repair succeeds."""
    from densesumo import atomic

    path = tmp_path / "episodes.csv"
    base = {k: "1" for k in COLUMNS}
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS)
        w.writeheader()
        w.writerows(dict(base, seed=str(k)) for k in range(3000))
        f.write("p,E1,E1/mix")  # torn by a killed run
    before = path.read_bytes()

    def killed(*args):
        raise OSError("killed while repairing")

    monkeypatch.setattr(atomic.os, "replace", killed)
    with pytest.raises(OSError, match="killed"):
        read_rows(path)
    assert path.read_bytes() == before and list(tmp_path.iterdir()) == [path]  # untouched, no temp file left
    monkeypatch.undo()
    rows = read_rows(path)
    assert [r["seed"] for r in rows] == [str(k) for k in range(3000)]
    assert path.read_text().endswith("\n") and len(read_rows(path)) == 3000


def test_a_torn_meta_json_is_a_one_line_error_not_a_traceback(tmp_path):
    from densesumo.errors import UserError
    from densesumo.evaluation.cli import main

    out = tmp_path / "out"
    out.mkdir()
    (out / "meta.json").write_text('{"runs": [{"comm')
    with pytest.raises(UserError, match="not a densesumo meta.json"):
        main([*ARGS, "--out", str(out)])
    assert (out / "meta.json").read_text() == '{"runs": [{"comm'


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_a_stopped_evaluation_says_so_in_one_line_and_leaves_nothing_behind(tmp_path, how):
    """Ctrl-C (SIGINT to the process group, as a terminal sends it) exits 130, SIGTERM to the command alone 143:
    one line, no traceback, the workers gone, no multiprocessing folder left in the temp directory, and the rows
    finished so far resumable."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    out = tmp_path / "out"
    # (400 episodes a policy, ~40 s: long enough that the signal always lands before the end — 40 once finished first)
    p = evaluate(out, "--workers", "2", "--episodes", "400", "--slots", "2", env={**os.environ, "TMPDIR": str(tmp)})
    deadline = time.time() + 120
    while time.time() < deadline and not (
            (out / "episodes.csv").exists() and len(read_rows(out / "episodes.csv", repair=False)) >= 2):
        time.sleep(0.1)
    if how == "ctrl-c":
        os.killpg(p.pid, signal.SIGINT)
    else:
        os.kill(p.pid, signal.SIGTERM)
    text, _ = p.communicate(timeout=120)
    assert p.returncode == (130 if how == "ctrl-c" else 143), text[-2000:]
    assert "Traceback" not in text and "BrokenPipe" not in text, text[-2000:]
    assert text.strip().splitlines()[-1].startswith("densesumo evaluate: stopped by")
    assert not list(tmp.glob("pymp-*"))
    assert 2 <= len(read_rows(out / "episodes.csv")) < 800
