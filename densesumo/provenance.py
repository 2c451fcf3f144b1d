"""Where a result came from: the git commit of the checkout and the versions of what it ran on.

Written next to every training run (``config.json``) and every evaluation (``meta.json``).
"""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata

from densesumo.paths import CHECKOUT

PACKAGES = ("densesumo", "eclipse-sumo", "libsumo", "sumolib", "gymnasium", "stable-baselines3", "torch", "numpy")


def git_commit() -> str:
    """HEAD of the checkout, with ``-dirty`` if tracked files differ from it ("unknown" outside git, or for an
    installed package: then the package version in ``package_versions`` says what ran)."""
    if CHECKOUT is None:
        return "unknown"
    try:
        out = subprocess.run(["git", "-C", str(CHECKOUT), "rev-parse", "HEAD"], capture_output=True, text=True)
        dirty = subprocess.run(["git", "-C", str(CHECKOUT), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True).stdout.strip()
    except OSError:
        return "unknown"
    return (out.stdout.strip() or "unknown") + ("-dirty" if dirty else "")


def package_versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def check_benchmark_version(found: int | None, where: str, advice: str) -> None:
    """Refuse to add episodes of this benchmark version to ``where``, which holds those of version ``found``
    (None: made before versions were written, i.e. version 1): the same seeds give other episodes there."""
    from densesumo import BENCHMARK_VERSION
    from densesumo.errors import UserError

    found = 1 if found is None else int(found)
    if found != BENCHMARK_VERSION:
        raise UserError(f"{where}: its episodes come from benchmark version {found}, this densesumo runs version "
                        f"{BENCHMARK_VERSION}, whose episodes differ (densesumo.BENCHMARK_VERSION): {advice} "
                        f"(nothing was changed)")
