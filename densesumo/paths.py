"""Where densesumo finds its road nets and shipped models, and where commands write by default.

The nets (``sumo_nets/``) and models (``models/``) are found, in this order:

1. ``DENSESUMO_HOME``, if set: a folder holding ``sumo_nets/`` and ``models/`` (a checkout, or a copy of them);
2. the checkout this package runs from (an editable install, or ``python -m densesumo`` in the repo);
3. the copies inside the installed package (``densesumo/data/``: a ``pip install .`` carries them).

Default output folders (``runs/``, ``results/``) are the checkout's when running from one, else the working
directory's.
"""

from __future__ import annotations

import os
from pathlib import Path

HOME_VARIABLE = "DENSESUMO_HOME"
_PACKAGE = Path(__file__).resolve().parent
_PARENT = _PACKAGE.parent
CHECKOUT: Path | None = _PARENT if (_PARENT / "sumo_nets").is_dir() and (_PARENT / "pyproject.toml").is_file() \
    else None
"""The repository this package runs from, or None for an installed package."""


def data_root() -> Path:
    """The folder holding ``sumo_nets/`` and ``models/`` (the module docstring's order)."""
    home = os.environ.get(HOME_VARIABLE)
    if home:
        root = Path(home).expanduser()
        if not (root / "sumo_nets").is_dir():
            raise FileNotFoundError(f"{HOME_VARIABLE}={home}: holds no sumo_nets/ folder; point it at a densesumo "
                                    f"checkout, or unset it")
        return root
    if CHECKOUT is not None:
        return CHECKOUT
    return _PACKAGE / "data"


def output_root() -> Path:
    """Where default output folders go: the checkout, else the working directory."""
    return CHECKOUT if CHECKOUT is not None else Path.cwd()


def shipped(relative: str | os.PathLike) -> Path:
    """A shipped file (``models/paper-e1/model.zip``, ``sumo_nets/…``) by its path in the repository."""
    return data_root() / relative


def locate(path: str | os.PathLike) -> Path:
    """``path`` as given if it is a file (or absolute); else the shipped file of that repository path
    (``models/paper-e1/model.zip`` from any working directory) if there is one; else ``path`` as given."""
    path = Path(path)
    if not path.is_file() and not path.is_absolute() and shipped(path).is_file():
        return shipped(path)
    return path
