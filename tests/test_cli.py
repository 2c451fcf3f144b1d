"""The CLI's one error path: a user error is one line on stderr and exit status 2, never a traceback."""

import csv
import json

import pytest

from densesumo.cli import main
from densesumo.evaluation.lock import FolderLock

SMALL = ["--experiment", "custom", "--experiments", "E1", "--drivers", "mixed", "--n-vehicles", "15",
         "--workers", "1", "--no-renders", "--quiet"]


def user_error(capsys, argv, match):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    assert match in err, err
    return err


def test_user_errors_are_one_line(tmp_path, capsys):
    out = str(tmp_path / "out")
    user_error(capsys, ["evaluate", "--policies", "ppo:nope.zip", "--out", out, *SMALL], "nope.zip not found")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a model")
    user_error(capsys, ["evaluate", "--policies", f"ppo:{bad}", "--out", out, *SMALL], "could not be loaded")
    user_error(capsys, ["evaluate", "--policies", "mpc:abc", "--out", out, *SMALL], "mpc:S,CF,CM")
    user_error(capsys, ["evaluate", "--policies", "nonsense", "--out", out, *SMALL], "unknown policy")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    user_error(capsys, ["evaluate", "--policies", "random", "--out", str(a_file), *SMALL], "is a file")
    user_error(capsys, ["evaluate", "--policies", "random", "--out", str(a_file / "sub"), *SMALL], "cannot write")
    user_error(capsys, ["evaluate", "--policies", "random", "--out", out, "--episodes", "0", *SMALL], "--episodes 0")
    user_error(capsys, ["sweep-mpc", "--episodes", "0", "--out", out], "--episodes 0")
    user_error(capsys, ["sweep-mpc", "--workers", "0", "--out", out], "--workers 0")
    user_error(capsys, ["train", "--resume", str(tmp_path)], "no config.json")
    user_error(capsys, ["fingerprint", "--episodes", "1", "--json", str(a_file)], "exists already")
    user_error(capsys, ["evaluate", "--policies", "sgan-mpc:nope.pt", "--out", out, *SMALL], "nope.pt not found")
    user_error(capsys, ["record", "--out", out, "--episodes", "0"], "--episodes 0")
    user_error(capsys, ["record", "--out", out, "--policies", "nonsense"], "unknown policy")
    user_error(capsys, ["record", "--out", out, "--cells", "E1/mixed"], "cell 'E1/mixed'")
    user_error(capsys, ["train-predictor", "--data", str(tmp_path), "--run-dir", out], "no manifest.json")
    assert not (tmp_path / "out" / "episodes.csv").exists()


@pytest.mark.parametrize("bad, match", [
    (["--n-vehicles", "0"], "n_vehicles=0"), (["--n-vehicles", "100000"], "n_vehicles=100000"),
    (["--gaps", "-1"], "gap_min_m=-1.0"), (["--gaps", "nan"], "gap_min_m=nan"), (["--gaps", "inf"], "gap_min_m=inf"),
    (["--experiments", "E3"], "experiment 'E3'"), (["--drivers", "foo"], "drivers 'foo'"),
])
def test_a_bad_scenario_argument_is_one_line_before_anything_is_written(tmp_path, capsys, bad, match):
    out = tmp_path / "out"
    user_error(capsys, ["evaluate", "--policies", "random", "--experiment", "custom", "--out", str(out), *bad],
               match)
    assert not out.exists()  # no folder, no lock, no file


def test_version_and_record_workers(tmp_path, capsys):
    assert main(["--version"]) == 0
    assert "benchmark version" in capsys.readouterr().out
    user_error(capsys, ["record", "--out", str(tmp_path / "r"), "--workers", "0"], "--workers 0")
    a_file = tmp_path / "file"
    a_file.write_text("x")
    user_error(capsys, ["record", "--out", str(a_file)], "is a file")


def test_debug_shows_the_traceback(tmp_path):
    with pytest.raises(ValueError, match="unknown policy"):
        main(["--debug", "evaluate", "--policies", "nonsense", "--out", str(tmp_path), *SMALL])


def test_a_second_evaluation_on_the_same_folder_is_refused(tmp_path, capsys):
    tmp_path.mkdir(exist_ok=True)
    with FolderLock(tmp_path):
        err = user_error(capsys, ["evaluate", "--policies", "random", "--out", str(tmp_path), "--episodes", "1",
                                  *SMALL], "another densesumo evaluate")
        import os

        assert f"pid {os.getpid()}" in err
    assert main(["evaluate", "--policies", "random", "--out", str(tmp_path), "--episodes", "1", *SMALL]) == 0


def rows(path):
    return list(csv.DictReader((path / "episodes.csv").open()))


def test_summary_is_rebuilt_from_every_row_for_the_requested_episodes(tmp_path, capsys):
    run = ["--out", str(tmp_path), *SMALL]
    assert main(["evaluate", "--policies", "random", "random", "--episodes", "3", *run]) == 0
    assert len(rows(tmp_path)) == 3  # named twice, run once
    assert main(["evaluate", "--policies", "scripted", "--episodes", "3", *run]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert set(summary) == {"random", "scripted"}  # the policies not asked for this time stay
    capsys.readouterr()
    assert main(["evaluate", "--policies", "random", "--episodes", "2", *run]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert all(s["n"] == 2 for cells in summary.values() for s in cells.values())
    assert "2 rows on disk are for seeds beyond the 2 requested" in capsys.readouterr().out
    assert "2 further rows on disk" in (tmp_path / "report.md").read_text()
    assert len(rows(tmp_path)) == 6


def test_render_episode_refuses_a_zero_frame_rate(tmp_path):
    from densesumo.errors import UserError
    from densesumo.evaluation.video import render_episode

    with pytest.raises(UserError, match="fps 0"):
        render_episode("random", 1, tmp_path / "e.gif", fps=0)
    assert not (tmp_path / "e.gif").exists()


def test_every_folder_a_command_writes_is_locked(tmp_path, capsys):
    """train (new and --resume), record and sweep-mpc refuse a folder another run holds, in one line naming
    its pid, and write nothing into it."""
    import dataclasses
    import os

    from training.presets import PRESETS

    run = tmp_path / "run"
    run.mkdir()
    with FolderLock(run):
        err = user_error(capsys, ["train", "--preset", "smoke", "--run-dir", str(run)], "another densesumo train")
        assert f"pid {os.getpid()}" in err and "--run-dir" in err
        assert [p.name for p in run.iterdir()] == [".lock"]
        (run / "config.json").write_text(json.dumps({"config": dataclasses.asdict(PRESETS["smoke"])}))
        user_error(capsys, ["train", "--resume", str(run)], "another densesumo train")
    for cmd, name in ((["record", "--episodes", "1", "--policies", "random"], "record"),
                      (["sweep-mpc", "--episodes", "1", "--variants", "3,0.25,2"], "sweep-mpc")):
        out = tmp_path / name
        out.mkdir()
        with FolderLock(out):
            user_error(capsys, [*cmd, "--out", str(out)], f"another densesumo {name}")
        assert [p.name for p in out.iterdir()] == [".lock"]


def test_train_refuses_a_bad_seed_or_a_file_as_its_folder_before_writing(tmp_path, capsys):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    user_error(capsys, ["train", "--preset", "smoke", "--run-dir", str(a_file)], "is a file")
    run = tmp_path / "run"
    user_error(capsys, ["train", "--preset", "smoke", "--seed", "-5", "--run-dir", str(run)], "--seed -5")
    assert not run.exists()
