"""The tools a user runs on result folders (``tools/``)."""

import importlib.util
import json
import sys

import pytest

from densesumo.errors import UserError
from densesumo.evaluation.lock import FolderLock
from densesumo.net import REPO_ROOT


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
    summary = {p: {cell: dict(stats, success_rate=sum(w) / 5)} for p, w in won.items()}
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    lines = ["policy,cell,seed,strict_success"] + [f"{p},{cell},{s},{bool(w)}" for p, ws in won.items()
                                                    for s, w in enumerate(ws)]
    (tmp_path / "episodes.csv").write_text("\n".join(lines) + "\n")
    out = ablation.table(tmp_path, "ppo:control")
    row = next(line for line in out.splitlines() if line.startswith("| `ppo:change`"))
    assert "**80.0** [30–90]" in row and "+2 / −1" in row and "| – |" in row  # winnable: not in this summary
    with pytest.raises(SystemExit, match="--control ppo:nope"):
        ablation.table(tmp_path, "ppo:nope")
