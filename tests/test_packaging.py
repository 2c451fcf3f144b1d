"""``pip install .`` (not editable) carries everything a run needs: the nets and the shipped models travel in the
package (``densesumo/data/``, ``densesumo/paths.py``), and the demo runs from another folder."""

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from densesumo.net import REPO_ROOT


def test_the_package_list_names_every_package():
    """pyproject.toml lists the packages by hand (the data folders are mapped in): none may be left out."""
    listed = set(tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(REPO_ROOT).parts) for top in ("densesumo", "training")
             for p in (REPO_ROOT / top).rglob("__init__.py")}
    assert found <= listed, found - listed


@pytest.mark.slow
def test_a_built_wheel_runs_the_demo_from_another_folder(tmp_path):
    import shutil

    src, wheel_dir = tmp_path / "src", tmp_path / "wheel"  # a copy: no build/ of an earlier build can leak in
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO_ROOT / name, src / name)
    for name in ("densesumo", "training", "sumo_nets", "models"):
        shutil.copytree(REPO_ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                    str(wheel_dir), str(src)], check=True, capture_output=True)
    (wheel,) = wheel_dir.glob("densesumo-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert "densesumo/data/sumo_nets/merge_3lane_x16.net.xml" in names
    assert "densesumo/data/models/paper-e1/model.zip" in names and not any(n.endswith(".pkl") for n in names)
    site = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
                   check=True, capture_output=True)
    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {**os.environ, "PYTHONPATH": str(site)}  # the installed copy, not this checkout
    env.pop("DENSESUMO_HOME", None)
    where = subprocess.run([sys.executable, "-c", "import densesumo.paths as p; print(p.CHECKOUT, p.data_root())"],
                           cwd=work, env=env, capture_output=True, text=True, check=True).stdout.split()
    assert where == ["None", str(site / "densesumo" / "data")]
    out = subprocess.run([sys.executable, "-m", "densesumo", "demo", "--episodes", "1", "--workers", "1"],
                         cwd=work, env=env, capture_output=True, text=True, timeout=1200)
    assert out.returncode == 0, out.stderr[-2000:]
    (demo,) = (work / "results").glob("demo-*")  # the default output folder: the working directory's
    assert (demo / "report.md").is_file() and (demo / "ppo_merge.gif").is_file()


def test_densesumo_home_points_at_another_copy(tmp_path, monkeypatch):
    import densesumo.paths as paths

    monkeypatch.setenv("DENSESUMO_HOME", str(tmp_path))
    with pytest.raises(FileNotFoundError, match="no sumo_nets"):
        paths.data_root()
    (tmp_path / "sumo_nets").mkdir()
    assert paths.data_root() == tmp_path and paths.shipped("models/x.zip") == tmp_path / "models" / "x.zip"
    monkeypatch.delenv("DENSESUMO_HOME")
    assert paths.data_root() == REPO_ROOT == Path(paths.CHECKOUT)
