#!/usr/bin/env python3
"""Rename a policy's rows in a ``densesumo evaluate`` folder, for a model that moved to another path.

    python tools/rename_policy.py results/paper-tables ppo:models/paper-e2/model.zip ppo:models/v2/paper-e2/model.zip

An evaluation folder keys its episodes by the policy as it was named (``ppo:models/paper-e2/model.zip``). When a
new model takes that path (a policy shipped in place of the one before), the old rows must follow the old model
to its new path first, or a rerun would take them for the new model's episodes. This rewrites ``episodes.csv``
with OLD's rows under NEW, atomically (the whole file or nothing), holding the folder's lock, and notes the
rename in ``renamed.txt`` (``meta.json`` keeps each run's command as typed, with the old name); rerun
``densesumo evaluate --out FOLDER`` with NEW among its policies to rebuild the summary and report (it runs no
episode NEW already has). Refused: a folder being written, OLD without rows, NEW with rows already.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
import time
from pathlib import Path

from densesumo.atomic import write_text
from densesumo.errors import UserError
from densesumo.evaluation.lock import FolderLock


def _field(value: str) -> str:
    """``value`` as the csv module writes a field (quoted where it holds a comma or a quote)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="").writerow([value])
    return buf.getvalue()


def rename(folder: Path, old: str, new: str) -> int:
    """OLD's rows of ``folder/episodes.csv`` renamed NEW; returns how many."""
    path = folder / "episodes.csv"
    if not path.is_file():
        raise UserError(f"{path}: not found (is {folder} a densesumo evaluate folder?)")
    if old == new:
        raise UserError(f"{old}: the old and the new name are the same")
    with FolderLock(folder, command="command", option="folder"):
        lines = path.read_bytes().decode("utf-8").split("\n")  # each line keeps its own \r, if any
        lines = [line + "\n" for line in lines[:-1]] + ([lines[-1]] if lines[-1] else [])
        header = next(csv.reader(lines[:1]), [])
        if not header or header[0] != "policy":
            raise UserError(f"{path}: its first column is not policy")
        names, n, out = set(), 0, [lines[0]]
        for line in lines[1:]:
            name = next(csv.reader([line]))[0]
            names.add(name)
            if name == old:  # only the first field changes: the rest of the line stays byte for byte
                if not line.startswith(_field(old)):
                    raise UserError(f"{path}: a row of {old} is not written as the csv module writes it")
                line = _field(new) + line[len(_field(old)):]
                n += 1
            out.append(line)
        if not n:
            raise UserError(f"{path}: no rows of {old} (policies there: {', '.join(sorted(names))})")
        if new in names:
            raise UserError(f"{path}: {new} has rows already; renaming {old} to it would mix two models")
        write_text(path, "".join(out))
        log = folder / "renamed.txt"  # the folder's meta.json keeps each run's command as it was typed
        past = log.read_text() if log.is_file() else ""
        write_text(log, past + f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {old} -> {new} ({n} rows)\n")
    return n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path)
    p.add_argument("old", help="the policy as the folder names it")
    p.add_argument("new", help="its new name")
    a = p.parse_args(argv)
    try:
        n = rename(a.folder, a.old, a.new)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{a.folder}/episodes.csv: {n} rows of {a.old} now {a.new}; rerun densesumo evaluate --out {a.folder} "
          f"with {a.new} among its policies to rebuild the summary and report")
    return 0


if __name__ == "__main__":
    sys.exit(main())
