"""The tools a user runs on result folders (``tools/``)."""

import importlib.util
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
