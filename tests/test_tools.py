"""The tools a user runs on result folders (``tools/``)."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from densesumo.errors import UserError
from densesumo.evaluation.lock import FolderLock
from densesumo.net import REPO_ROOT
from densesumo.stats import paired_difference


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / "tools" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


ROWS = ("policy,cell,seed,outcome\r\n"
        "ppo:models/paper-e2/model.zip,E2/mixed,1,success\r\n"
        "\"mpc:3,0.25,2\",E2/mixed,1,collision\n"
        "ppo:models/paper-e2/model.zip,E2/mixed,2,\"dead, end\"\n")


def test_renaming_a_policy_changes_its_first_field_only_and_refuses_a_mix(tmp_path, capsys):
    rename = _tool("rename_policy")
    (tmp_path / "episodes.csv").write_bytes(ROWS.encode())
    assert rename.main([str(tmp_path), "ppo:models/paper-e2/model.zip", "ppo:models/v2/paper-e2/model.zip"]) == 0
    assert (tmp_path / "episodes.csv").read_bytes() == ROWS.replace(
        "ppo:models/paper-e2/", "ppo:models/v2/paper-e2/").encode()  # each line's own ending kept
    assert "2 rows" in capsys.readouterr().out
    assert (tmp_path / "renamed.txt").read_text().endswith(
        " ppo:models/paper-e2/model.zip -> ppo:models/v2/paper-e2/model.zip (2 rows)\n")
    assert rename.main([str(tmp_path), "mpc:3,0.25,2", "a,b"]) == 0
    assert b'\n"a,b",E2/mixed,1,collision\n' in (tmp_path / "episodes.csv").read_bytes()
    before = (tmp_path / "episodes.csv").read_bytes()
    with pytest.raises(UserError, match="has rows already"):
        rename.rename(tmp_path, "a,b", "ppo:models/v2/paper-e2/model.zip")
    with pytest.raises(UserError, match="no rows of ppo:gone"):
        rename.rename(tmp_path, "ppo:gone", "x")
    with FolderLock(tmp_path), pytest.raises(UserError, match="being written"):
        rename.rename(tmp_path, "a,b", "c")
    assert (tmp_path / "episodes.csv").read_bytes() == before
    assert rename.main([str(tmp_path / "missing"), "a", "b"]) == 2
    assert "not found" in capsys.readouterr().err


def test_the_ablation_table_pairs_each_row_with_the_control_seed_by_seed(tmp_path):
    ablation = _tool("ablation_table")
    cell = "E1/mixed/N60/gap0.5/L3"
    won = {"ppo:control": [1, 1, 0, 0, 1], "ppo:change": [1, 0, 1, 1, 1]}
    stats = dict(n=5, success_ci95=[0.3, 0.9], paper_success_rate=0.8, at_fault_collision_rate=0.2,
                 at_fault_winnable_rate=None, hard_brake_rate=0.4, time_to_merge_s={"mean": 9.0})

    def write(won: dict[str, list[int]]) -> None:  # the folder's summary and episodes for these seeds' outcomes
        summary = {p: {cell: dict(stats, success_rate=sum(w) / 5)} for p, w in won.items()}
        (tmp_path / "summary.json").write_text(json.dumps(summary))
        lines = ["policy,cell,seed,strict_success"] + [f"{p},{cell},{s},{bool(w)}" for p, ws in won.items()
                                                        for s, w in enumerate(ws)]
        (tmp_path / "episodes.csv").write_text("\n".join(lines) + "\n")

    write(won)
    out = ablation.table(tmp_path, "ppo:control")
    row = next(line for line in out.splitlines() if line.startswith("| `ppo:change`"))
    assert "**80.0** [30–90]" in row and "+2 / −1" in row and "| – |" in row  # winnable: not in this summary
    with pytest.raises(SystemExit, match="--control ppo:nope"):
        ablation.table(tmp_path, "ppo:nope")

    # behind the shield: each shield: row under its policy's, paired with the shielded control
    write({**won, "shield:ppo:change": [0, 0, 1, 1, 1], "shield:ppo:control": [1, 1, 1, 0, 0]})
    rows = [line for line in ablation.table(tmp_path, "ppo:control").splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["ppo:control", "shield:ppo:control", "ppo:change",
                                              "shield:ppo:change"]
    assert "+2 / −2 (shielded)" in rows[3]  # seeds 3, 4 won; 0, 1 lost against the shielded control

    # acting on the Beta mode: under its policy's row too, paired with the control on its mode
    write({**won, "ppo-mode:change": [0, 1, 1, 1, 1], "ppo-mode:control": [0, 0, 1, 1, 1]})
    rows = [line for line in ablation.table(tmp_path, "ppo:control").splitlines() if line.startswith("| `")]
    assert [r.split("`")[1] for r in rows] == ["ppo:control", "ppo-mode:control", "ppo:change", "ppo-mode:change"]
    assert "+1 / −0 (both on the mode)" in rows[3]
    for spec in ("shield:ppo-mode:runs/x/model.zip", "ppo-mode:p", "shield:ppo:p", "shield-ahead:ppo:p", "ppo:p"):
        assert ablation._played(*ablation._split(spec)) == spec
    assert ablation._split("shield:ppo-mode:p") == ("shield:ppo-mode:", "ppo:p")


def test_the_ablation_table_says_what_each_run_was_trained_with_and_from_where_if_not_the_control_start(
        tmp_path, monkeypatch):
    ablation = _tool("ablation_table")
    monkeypatch.setattr(ablation, "REPO", tmp_path)
    monkeypatch.chdir(tmp_path)

    def run(name: str, preset: str, init_from: str = "", steps: int = 2_000_000) -> str:
        (tmp_path / "runs" / name).mkdir(parents=True)
        (tmp_path / "runs" / name / "config.json").write_text(json.dumps(
            {"config": dict(preset=preset, total_steps=steps, init_from=init_from)}))
        return f"ppo:runs/{name}/model.zip"

    start = "runs/start/model.zip"
    assert ablation.describe(run("start", "paper-e1", "models/old.zip", 10_000_000), start).endswith(
        "mixed drivers), 10M steps")  # the start's own start is not the table's
    assert ablation.describe(run("wide", "e1-wide", start), start).startswith("`e1-wide`: every layer twice as wide")
    assert "from" not in ablation.describe("shield:" + run("ctl", "paper-e1", start), start)
    other = ablation.describe(run("cur", "curriculum-fine", "runs/c10/model.zip", 10_000_000), start)
    assert other == ("`curriculum-fine`: the curriculum preset (one policy for the Fig. 4 grid) at a fifth of the "
                     "learning rate, 10M steps from `runs/c10/model.zip`")
    assert ablation.describe(run("new", "paper-e1", "", 10_000_000), start).endswith("10M steps from scratch")
    assert ablation.describe("mpc:2,0.1,2", start) == "–"


@pytest.mark.slow
def test_the_run_queue_starts_stops_resumes_and_skips_finished_runs(tmp_path):
    import os
    import signal
    import subprocess
    import time

    queue = tmp_path / "queue.txt"
    queue.write_text("a --preset smoke --total-steps 512\n# not a run\nb --preset smoke --total-steps 6144 --seed 4\n")
    tool = [sys.executable, str(REPO_ROOT / "tools" / "run_queue.py"), str(queue)]
    proc = subprocess.Popen([*tool, "--parallel", "2"], cwd=tmp_path, stdout=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and not ((tmp_path / "a" / "model.zip").is_file()
                                               and list((tmp_path / "b" / "checkpoints").glob("model_*_steps.zip"))):
        time.sleep(0.5)
    os.kill(proc.pid, signal.SIGTERM)  # a session ending: every run stops with a checkpoint
    out, _ = proc.communicate(timeout=240)
    state = subprocess.run([*tool, "--status"], cwd=tmp_path, capture_output=True, text=True).stdout
    assert "a: done" in state and "b: stopped, newest checkpoint" in state and "of 6,144 steps" in state, out + state
    out = subprocess.run([*tool, "--parallel", "2"], cwd=tmp_path, capture_output=True, text=True, timeout=400).stdout
    assert "a:" not in out and "b: stopped, newest checkpoint" in out and "--resume b" in out  # a is skipped, b resumed
    assert (tmp_path / "b" / "model.zip").is_file() and (tmp_path / "b.resume1.log").is_file()
    listed = subprocess.run([*tool, "--files"], cwd=tmp_path, capture_output=True, text=True).stdout.split()
    assert {"a/model.zip", "b/model.zip", "b/resume1.json", "b.log", "b.resume1.log"} <= set(listed)


def test_the_bound_tool_writes_every_cell_of_an_experiment_and_keeps_an_existing_file(tmp_path, capsys):
    bound = _tool("dense_start_bound")
    out = tmp_path / "bound.json"
    assert bound.main(["--episodes", "2", "--json", str(out)]) == 0
    cells = json.loads(out.read_text())["cells"]
    assert sorted(cells) == sorted(f"{e} {d}" for e in ("E1", "E2") for d in ("cooperative", "mixed", "aggressive"))
    assert all(c["episodes"] == 2 and set(c["lost"]) <= {2_000_000_000, 2_000_000_001} for c in cells.values())
    assert all(c["reachable_share"] <= 1.0 - c["lost_share"] and set(c["boxed"]) <= {2_000_000_000, 2_000_000_001}
               for c in cells.values())
    assert capsys.readouterr().out.count("\n| E") == 6
    before = out.read_bytes()
    with pytest.raises(SystemExit):
        bound.main(["--episodes", "2", "--json", str(out)])  # refused: the file exists
    assert out.read_bytes() == before
    from densesumo.evaluation.experiments import heatmap

    keys = {bound.key(c) for c in heatmap()}
    assert len(keys) == 60 and "E2/mixed/N90/gap0.5/L3" in keys


def test_the_union_counts_a_seed_won_by_any_policy_and_splits_the_rest_by_the_bounds(tmp_path, capsys):
    union = _tool("seed_union")
    cell = "E1/mixed/N60/gap0.5/L3"
    header = "policy,cell,seed,strict_success,paper_success,authors_success,collision_class,steps\n"
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    # seeds 1-6: 1 won by both, 2 by p only, 3 by q only; 4 ceiling, 5 boxed, 6 lost for no known reason;
    # both creep on 5 and 6, q on 2 (half the policies), p into a standing car at the start of 4 (no creep)
    won = {"p": [1, 2], "q": [1, 3]}
    creep = {"p": {5: 40, 6: 40, 4: 3}, "q": {5: 40, 6: 40, 2: 40}}
    for folder, policy in ((a, "p"), (b, "q")):
        (folder / "episodes.csv").write_text(header + "".join(
            f"{policy},{cell},{s},{s in won[policy]},False,False,"
            f"{'stopped_vehicle' if s in creep[policy] else ''},{creep[policy].get(s, 200)}\n" for s in range(1, 7)))
    (b / "episodes.csv").write_text((b / "episodes.csv").read_text() + "q,E2/mixed/N60/gap0.5/L3,1,True,True,True,,\n")
    bound = tmp_path / "bound.json"
    bound.write_text(json.dumps({"cells": {"E1 mixed": {"seeds": [4], "no_room": [], "boxed": [5]},
                                           "E2 mixed": {"seeds": [], "no_room": [], "boxed": []}}}))
    assert union.main([str(a), str(b), "--bound", str(bound)]) == 0
    out = capsys.readouterr().out
    assert f"| {cell} | 2 | 6 | 33.3 % | 50.0 % | 1 | 0 | 1 | 1 | 4 | 50.0 % | 75.0 % | 3 | 2 | 1 |" in out
    e2 = "| E2/mixed/N60/gap0.5/L3 | 1 | 1 | 100.0 % | 100.0 % | 0 | 0 | 0 | 0 | 1 | 100.0 % | 100.0 % | 0 | 0 | 0 |"
    assert e2 in out

    # without --bound: the bounds the folders' ceiling.json measured (the boxed-in seeds only where measured)
    everyone = list(range(1, 7))
    (a / "ceiling.json").write_text(json.dumps({cell: {"measured": everyone, "seeds": [4], "no_room": [],
                                                       "boxed_measured": everyone, "boxed": [5]}}))
    (b / "ceiling.json").write_text(json.dumps({"E2/mixed/N60/gap0.5/L3": {"measured": [1], "seeds": [],
                                                                           "no_room": []}}))
    assert union.main([str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert f"| {cell} | 2 | 6 | 33.3 % | 50.0 % | 1 | 0 | 1 | 1 | 4 | 50.0 % | 75.0 % |" in out
    # the boxed-in seeds not measured there
    assert "| E2/mixed/N60/gap0.5/L3 | 1 | 1 | 100.0 % | 100.0 % |" + " – |" * 7 + " 0 | 0 | – |" in out

    with pytest.raises(SystemExit, match="not found"):
        union.main([str(tmp_path / "missing")])
    with pytest.raises(SystemExit):
        union.main([str(a), "--bound", str(tmp_path / "missing.json")])
    assert "not found" in capsys.readouterr().err


def test_the_headline_table_adds_the_bounds_rows_and_refuses_a_bound_without_the_boxed_seeds(tmp_path, capsys):
    headline = _tool("headline_table")
    cells = {f"{e} {d}": dict(boxed_share=0.018, reachable_share=0.906) for e in ("E1", "E2")
             for d in ("cooperative", "mixed", "aggressive")}
    summary = {"ppo:x": {f"{e}/{d}/N60/gap0.5/L3": dict(
        experiment=e, drivers=d, n_vehicles=60, gap_min_m=0.5, n=500, success_rate=0.8, paper_success_rate=0.8,
        authors_success_rate=0.8, dense_start_ceiling=0.05) for e in ("E1", "E2")
        for d in ("cooperative", "mixed", "aggressive")}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    bound = tmp_path / "bound.json"
    bound.write_text(json.dumps({"cells": cells}))
    assert headline.main([str(tmp_path), "--bound", str(bound)]) == 0
    out = capsys.readouterr().out
    assert "| reachable at most: outside all three | " + " | ".join(["90.6 %"] * 6) + " |" in out
    assert "| boxed in by the lane-0 queue" in out
    del cells["E2 mixed"]["boxed_share"]
    bound.write_text(json.dumps({"cells": cells}))
    with pytest.raises(SystemExit):
        headline.main([str(tmp_path), "--bound", str(bound)])
    assert "with the boxed-in seeds" in capsys.readouterr().err


def test_the_headline_table_takes_the_boxed_seeds_from_a_folder_that_has_them(tmp_path, capsys):
    headline = _tool("headline_table")
    summary = {"ppo:x": {f"{e}/{d}/N60/gap0.5/L3": dict(
        experiment=e, drivers=d, n_vehicles=60, gap_min_m=0.5, n=500, success_rate=0.8, paper_success_rate=0.8,
        authors_success_rate=0.8, dense_start_ceiling=0.05, no_room_share=0.026, success_bound=0.924,
        boxed_share=0.018, reachable_share=0.906) for e in ("E1", "E2")
        for d in ("cooperative", "mixed", "aggressive")}}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert headline.main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| boxed in by the lane-0 queue (measured, not proven: docs/benchmark.md) | " + " | ".join(["1.8 %"] * 6) \
        in out
    assert "| reachable at most: outside all three | " + " | ".join(["90.6 %"] * 6) + " |" in out
    for c in summary["ppo:x"].values():  # a folder from before the boxed seeds: no such rows
        c["boxed_share"] = c["reachable_share"] = None
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    assert headline.main([str(tmp_path)]) == 0
    assert "reachable" not in capsys.readouterr().out


def test_the_heatmap_table_counts_cells_over_the_threshold_and_above_each_other_policy(tmp_path, capsys):
    heatmap = _tool("heatmap_table")

    def grid(rates: list[float], reachable: list[float | None]) -> dict:
        return {f"{e}/mixed/N{n}/gap0.5/L3": dict(experiment=e, n=50, success_rate=r, paper_success_rate=r,
                                                  reachable_success_rate=q)
                for (e, n), r, q in zip([("E1", 15), ("E1", 30), ("E2", 15), ("E2", 30)], rates, reachable,
                                        strict=True)}

    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "summary.json").write_text(json.dumps({"ppo:c": grid([0.9, 0.8, 0.96, 0.5], [0.95, 0.9, 1.0, 0.6])}))
    (b / "summary.json").write_text(json.dumps({"mpc:x": grid([0.7, 0.8, 0.98, 0.4], [None] * 4)}))
    assert heatmap.main([str(a), str(b), "--policy", "ppo:c"]) == 0
    rows = capsys.readouterr().out.splitlines()[2:]
    assert rows[0] == "| `ppo:c` | **85.0** (85.0) | **73.0** (73.0) | 2 | 3 | – |"
    assert rows[1] == "| `mpc:x` | **75.0** (75.0) | **69.0** (69.0) | 1 | – | 2 of 4 (1) |"  # reachable: not measured
    with pytest.raises(SystemExit, match="--policy ppo:nope"):
        heatmap.main([str(a), "--policy", "ppo:nope"])
    with pytest.raises(SystemExit, match="in an earlier folder"):
        heatmap.main([str(a), str(a), "--policy", "ppo:c"])


def test_averaging_policies_gives_the_weighted_mean_of_their_weights_and_overwrites_nothing(tmp_path, capsys):
    import io
    import zipfile

    import torch as th

    from densesumo.actor import load_actor, load_state
    from densesumo.paths import locate

    average = _tool("average_policies")
    shipped = locate("models/paper-e1/model.zip")
    state = load_state(shipped)
    shifted = tmp_path / "shifted" / "model.zip"  # the shipped model with every weight 2 higher
    shifted.parent.mkdir()
    blob = io.BytesIO()
    th.save({k: v + 2.0 for k, v in state.items()}, blob)
    with zipfile.ZipFile(shipped) as src, zipfile.ZipFile(shifted, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, blob.getvalue() if item.filename == "policy.pth" else src.read(item.filename))

    assert average.main([str(tmp_path / "mean"), str(shipped), str(shifted), "--weights", "3", "1"]) == 0
    mean = load_state(tmp_path / "mean" / "model.zip")
    assert all(th.allclose(mean[k], state[k] + 0.5, atol=1e-6) for k in state)
    assert (tmp_path / "mean" / "vecnormalize.json").read_bytes() == (shipped.parent / "vecnormalize.json").read_bytes()
    source = json.loads((tmp_path / "mean" / "SOURCE.json").read_text())
    assert [a["weight"] for a in source["averaged"]] == [0.75, 0.25]
    with zipfile.ZipFile(tmp_path / "mean" / "model.zip") as z, zipfile.ZipFile(shipped) as s:
        assert sorted(z.namelist()) == sorted(s.namelist())  # the first model's layout: --init-from takes it

    # a policy averaged with itself acts exactly as it does
    assert average.main([str(tmp_path / "self"), str(shipped), str(shipped)]) == 0
    obs = {"grid": np.random.default_rng(0).random((4, 3, 101)).astype(np.float32),
           "ego": np.linspace(-1, 1, 9).astype(np.float32)}
    assert (load_actor(tmp_path / "self" / "model.zip").act(obs) == load_actor(shipped).act(obs)).all()

    before = (tmp_path / "mean" / "model.zip").read_bytes()
    assert average.main([str(tmp_path / "mean"), str(shipped), str(shifted)]) == 2
    assert "does not overwrite" in capsys.readouterr().err
    assert (tmp_path / "mean" / "model.zip").read_bytes() == before
    with pytest.raises(UserError, match="at least two"):
        average.average_states([state], [1.0])
    with pytest.raises(UserError, match="other tensors"):
        average.average_states([state, {k: v for k, v in state.items() if k != "action_net.bias"}], [1.0, 1.0])
    with pytest.raises(UserError, match="≥ 0"):
        average.average_states([state, state], [1.0, -1.0])
    (tmp_path / "junk.zip").write_bytes(b"not a zip")
    assert average.main([str(tmp_path / "junk-mean"), str(shipped), str(tmp_path / "junk.zip")]) == 2
    assert not (tmp_path / "junk-mean").exists()


def test_paired_seeds_counts_the_seeds_one_policy_wins_alone_and_tests_the_split(tmp_path, capsys):
    import csv

    from densesumo.evaluation.runner import COLUMNS

    paired = _tool("paired_seeds")
    assert paired.sign_test(0, 0) == 1.0
    assert paired.sign_test(33, 15) == paired.sign_test(15, 33) == pytest.approx(0.0133, abs=1e-4)
    assert paired.sign_test(5, 0) == pytest.approx(2 / 32)
    # 900 pairs, 12 won by A alone and 11 by B: A 0.1 points above B, +-1.0 (from the per-seed differences' sd)
    d, half = paired_difference(12, 11, 900)
    assert d == pytest.approx(1 / 900) and half == pytest.approx(1.96 * math.sqrt((23 - 1 / 900) / 899 / 900))
    assert paired_difference(3, 3, 10) == (0.0, pytest.approx(1.96 * math.sqrt(6 / 9 / 10)))
    assert paired_difference(0, 0, 50) == (0.0, 0.0) and math.isnan(paired_difference(1, 0, 1)[1])

    def folder(name: str, rows: list[tuple[str, str, int, bool]]):
        (tmp_path / name).mkdir()
        with (tmp_path / name / "episodes.csv").open("w", newline="") as f:
            w = csv.DictWriter(f, COLUMNS, restval="")
            w.writeheader()
            w.writerows(dict(policy=p, experiment=c[:2], cell=c, seed=s, strict_success=ok, paper_success=True,
                             hard_brake=not ok, outcome="success" if ok else "collision",
                             ego_at_fault="" if ok else p == "A") for p, c, s, ok in rows)
        return str(tmp_path / name)

    # A wins seeds 1-6 of E1 alone, B wins seed 7 alone; E2's seed is a tie; seed 9 has no pair
    a = folder("a", [("A", "E1/x", s, s <= 6) for s in range(1, 8)] + [("A", "E2/x", 8, True), ("A", "E2/x", 9, True)])
    b = folder("b", [("B", "E1/x", s, s == 7) for s in range(1, 8)] + [("B", "E2/x", 8, True)])
    assert paired.main([a, b, "A", "B"]) == 0
    out = capsys.readouterr().out
    assert f"| E1 | 7 | 6 | 1 | {paired.sign_test(6, 1):.3g} | +71.4 ± " in out
    assert "| E2 | 1 | 0 | 0 | 1 |" in out
    assert "| all | 8 | 6 | 1 |" in out
    assert "1 episodes of one policy only" in out
    assert paired.main([a, b, "A", "B", "--rule", "paper"]) == 0  # by the paper's rule both always succeed
    assert "| all | 8 | 0 | 0 | 1 |" in capsys.readouterr().out
    assert paired.main([a, b, "A", "B", "--event", "hard_brake"]) == 0  # here a failed episode braked hard
    out = capsys.readouterr().out
    assert "hard_brake in A's, not B's (+)" in out and "| all | 8 | 1 | 6 |" in out
    assert paired.main([a, b, "A", "B", "--event", "ego_at_fault"]) == 0  # A's one collision is its fault, B's not
    assert "| all | 8 | 1 | 0 |" in capsys.readouterr().out
    # a creep: into a standing car after the start (A's at step 30); a standing car hit at step 3 is the dense start's
    (tmp_path / "creep").mkdir()
    with (tmp_path / "creep" / "episodes.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, restval="")
        w.writeheader()
        w.writerows(dict(policy=p, experiment="E1", cell="E1/x", seed=1, outcome="collision", steps=n,
                         collision_class="stopped_vehicle", ego_at_fault=True) for p, n in (("A", 30), ("B", 3)))
    assert paired.main([str(tmp_path / "creep"), "A", "B", "--event", "creep"]) == 0
    assert "| E1 | 1 | 1 | 0 |" in capsys.readouterr().out
    assert paired.main([str(tmp_path / "creep"), "A", "B", "--event", "ego_at_fault"]) == 0
    assert "| E1 | 1 | 0 | 0 |" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="C: no episodes"):
        paired.main([a, b, "A", "C"])
    with pytest.raises(SystemExit, match="name one of them"):
        paired.main([a, b, folder("c", [("A", "E1/x", 1, True)]), "A", "B"])
    with pytest.raises(SystemExit, match="rows without authors_success"):
        paired.main([a, b, "A", "B", "--rule", "authors"])


def test_the_run_queue_reads_its_file_again_takes_appended_runs_and_starts_each_once(tmp_path, monkeypatch):
    queue_tool = _tool("run_queue")
    queue = tmp_path / "queue.txt"
    fake = tmp_path / "fake_train.py"  # a trainer that finishes at once: a model, or exit 3 with --fail
    fake.write_text(
        "import pathlib, sys\n"
        "args = sys.argv[1:]\n"
        "run = pathlib.Path(args[args.index('--run-dir') + 1])\n"
        "run.mkdir(parents=True, exist_ok=True)\n"
        "with open(run.parent / 'starts.txt', 'a') as f:\n"
        "    f.write(run.name + '\\n')\n"
        "if '--append' in args:  # a run appended to the queue while the queue runs\n"
        "    with open(args[args.index('--append') + 1], 'a') as f:\n"
        "        f.write('runs/b --seed 1\\nruns/c --fail\\n')\n"
        "if '--fail' in args:\n"
        "    sys.exit(3)\n"
        "(run / 'model.zip').write_text('')\n")
    monkeypatch.setattr(queue_tool, "TRAIN", [sys.executable, str(fake)])
    monkeypatch.chdir(tmp_path)
    queue.write_text(f"runs/a --append {queue}\n")
    (tmp_path / "runs").mkdir()
    assert queue_tool.run_queue(queue, parallel=1, poll_s=0.01) == 1  # c failed
    assert (tmp_path / "runs/a/model.zip").is_file() and (tmp_path / "runs/b/model.zip").is_file()
    assert (tmp_path / "runs/starts.txt").read_text().split() == ["a", "b", "c"]  # c tried once, not again
    assert queue_tool.run_queue(queue, parallel=2, poll_s=0.01) == 1  # a and b done: only c again
    assert (tmp_path / "runs/starts.txt").read_text().split() == ["a", "b", "c", "c"]
    queue.write_text("runs/a\nruns/a\n")
    with pytest.raises(queue_tool.QueueError, match="queued twice"):
        queue_tool.read_queue(queue)


def test_the_ablation_curves_draw_a_panel_per_run_over_the_control_and_leave_out_runs_without_a_curve(
        tmp_path, capsys):
    curves = _tool("ablation_curves")

    def run(name: str, preset: str, strict: list[float], **env) -> Path:
        folder = tmp_path / name
        folder.mkdir()
        (folder / "config.json").write_text(json.dumps({"config": {"preset": preset, "env": env}}))
        if strict:
            (folder / "eval.csv").write_text("timesteps,strict_success_rate\n" + "".join(
                f"{500_000 * (k + 1)},{v}\n" for k, v in enumerate(strict)))
        return folder

    control = run("abl-paper-e1", "paper-e1", [0.8, 0.85])
    shielded = run("abl-e1-shield-trained", "e1-shield-trained", [0.7, 0.75], shield=True)
    again = run("abl-e1-wide-2", "e1-wide", [0.8, 0.9])
    fresh = run("abl-e1-fresh", "e1-low-entropy", [])
    assert curves.title(shielded) == "e1-shield-trained, validated behind the shield"
    assert curves.title(again) == "e1-wide (e1-wide-2)"
    summary = {f"ppo:{again}/model.zip": {"E1/mixed/N60/gap0.5/L3": {"success_rate": 0.88}}}
    assert curves.final_rate(summary, again) == 0.88 and curves.final_rate(summary, control) is None
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "summary.json").write_text(json.dumps(summary))
    out = tmp_path / "fig" / "curves.png"
    assert curves.main([str(control), str(shielded), str(again), str(fresh), "--results", str(tmp_path / "res"),
                        "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"{fresh}: no eval.csv yet; left out" in printed and "(2 panels)" in printed
    assert out.read_bytes().startswith(b"\x89PNG")
    drawn = out.read_bytes()
    with pytest.raises(SystemExit):
        curves.main([str(control), str(again), "--out", str(out)])  # it exists: redrawn only with --force
    assert out.read_bytes() == drawn
    assert curves.main([str(control), str(again), "--out", str(out), "--force"]) == 0
    assert out.read_bytes() != drawn  # one panel now
    with pytest.raises(SystemExit):
        curves.main([str(control), str(fresh), "--out", str(out), "--force"])  # nothing to draw
    with pytest.raises(SystemExit):
        curves.main([str(control), str(tmp_path / "nowhere"), "--out", str(out), "--force"])


def test_the_memory_tool_finds_no_effect_in_a_zero_memory_and_one_in_a_used_memory(tmp_path, capsys):
    import torch as th

    from densesumo.actor import load_state
    from densesumo.env import DenseMergeEnv
    from densesumo.policies import RecurrentBetaPolicy, recurrent_from

    tool = _tool("memory_effect")
    env = DenseMergeEnv()
    try:
        fresh = RecurrentBetaPolicy(env.observation_space, env.action_space, lambda _: 1e-4).state_dict()
    finally:
        env.close()
    state = recurrent_from(load_state(REPO_ROOT / "models" / "paper-e1" / "model.zip"), fresh)
    th.save(state, tmp_path / "zero.pt")
    gen = th.Generator().manual_seed(0)
    used = {k: (th.randn(v.shape, generator=gen) * 0.3 if k.startswith("lstm_actor.") else v) for k, v in state.items()}
    th.save(used, tmp_path / "used.pt")
    assert tool.main([str(tmp_path / "zero.pt"), "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "1 episodes" in out and "mean |difference| 0.000, 95th percentile 0.000" in out and ": 0.0 %" in out
    assert tool.main([str(tmp_path / "used.pt"), "--episodes", "1"]) == 0
    assert ": 0.0 %" not in capsys.readouterr().out
    with pytest.raises(SystemExit):
        tool.main([str(REPO_ROOT / "models" / "paper-e1" / "model.zip")])
    assert "a feedforward policy" in capsys.readouterr().err


def test_the_creep_tool_holds_the_ego_behind_a_standing_car_and_prices_the_wait_under_both_stall_rules(
        tmp_path, capsys):
    """Seed 1800000028 of E1 mixed is a creep seed: its ego stands 0.2 m behind a car queued in lane 0 from the start's
    first second on, and that car never leaves. Full braking waits there 194 steps to the timeout, charged −2 for
    each on the authors' stall rule, and only for the step it stops on the recipe's."""
    import csv

    from densesumo.evaluation.runner import COLUMNS

    creep_wait = _tool("creep_wait")
    cell = dict(policy="brake", experiment="E1", cell="E1/mixed/N60/gap0.5/L3", lanes="3", n_vehicles="60",
                drivers="mixed", stop_and_go="0.0", gap_min_m="0.5")
    with open(tmp_path / "episodes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, COLUMNS, restval="")
        w.writeheader()
        w.writerow({**cell, "seed": "1800000028", "outcome": "collision", "steps": "30",
                    "collision_class": "stopped_vehicle"})  # a creep's row (the brake policy's own episode: a timeout)
        w.writerow({**cell, "seed": "7", "outcome": "success", "steps": "40", "time_to_merge": "6.0"})
    assert creep_wait.main([str(tmp_path), "brake"]) == 0
    out = capsys.readouterr().out
    assert "brake: 1 creeps in 2 episodes" in out
    line = next(x for x in out.splitlines() if "| 1800000028 |" in x).split(" | ")
    step, gap = line[2].split(", ")
    assert step == "6" and 0.0 < float(gap) < 1.0  # stood still within the start's first second, closer than 1 m
    assert line[3] == "timeout" and int(line[4]) > 190 and line[5] == "timeout (194)"  # held every step after
    authors, on_stop = ([float(v) for v in cellv.strip(" |").split(" / ")] for cellv in line[6:8])
    assert authors[0] == authors[1] and on_stop[0] == on_stop[1]  # braking already: held changes nothing
    assert on_stop[0] - authors[0] > 200.0  # ~ 2 a step over 194 discounted steps
    assert "replayed as creeps: 0 of 1" in out
    with pytest.raises(SystemExit):
        creep_wait.main([str(tmp_path), "rule"])  # no episodes of it
    with pytest.raises(SystemExit):
        creep_wait.main([str(tmp_path / "nowhere"), "brake"])
    with pytest.raises(SystemExit):
        creep_wait.main([str(tmp_path), "brake", "--within", "0"])


@pytest.mark.slow
def test_the_training_profile_times_every_phase_of_a_run_and_the_interleaved_steps(tmp_path, capsys):
    tool = _tool("profile_train")
    run = tmp_path / "run"
    assert tool.main(["--", "--preset", "smoke", "--total-steps", "512", "--processes", "2", "--run-dir",
                      str(run)]) == 0
    out = capsys.readouterr().out
    rows = {line.split(" | ")[0].strip("| "): line.split(" | ")[1:] for line in out.splitlines()
            if line.startswith("| ") and not line.startswith("| phase")}
    # the smoke preset: 2 scenarios as the local worker's 1 and a worker process's 1, 256 steps, one update
    assert int(rows["local worker's step"][1]) == 256 and int(rows["wait for the worker processes"][1]) == 256
    assert int(rows["policy forward pass"][1]) >= 256 and int(rows["PPO update"][1]) == 1
    assert (run / "model.zip").is_file()
    assert tool.interleave(rounds=1, block=3) == 0
    out = capsys.readouterr().out
    assert all(f"| {side} |" in out for side in ("nothing", "forward pass", "1 ms busy loop", "32 MB swept"))
    assert tool.layouts(rounds=1, steps=5) == 0
    out = capsys.readouterr().out
    assert "| local |" in out and "| pipelined |" in out
    with pytest.raises(SystemExit):
        tool.main([])
