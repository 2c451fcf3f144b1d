#!/usr/bin/env python
"""Convert reward normalisers from SB3's pickle (``vecnormalize*.pkl``) to densesumo's JSON, beside each.

    python tools/convert_normaliser.py models/*/vecnormalize.pkl [--remove]

Each pickle is read with the allow-list of ``training/safe_load.py`` (a crafted one is refused, nothing in it
runs); the JSON holds the same settings and statistics, its floats exact. ``--remove`` deletes each pickle once
its JSON is written and reads back equal.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from densesumo.errors import UserError  # noqa: E402
from training.safe_load import check_normaliser, pickled_normaliser_state, write_state  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("pickles", nargs="+", type=Path)
    ap.add_argument("--remove", action="store_true", help="delete each pickle once its JSON reads back equal")
    args = ap.parse_args(argv)
    for pkl in args.pickles:
        out = pkl.with_suffix(".json")
        try:
            state = pickled_normaliser_state(pkl)
            if out.exists():
                raise UserError(f"{out} exists; not overwritten")
            write_state(state, out)
            check_normaliser(out)
        except UserError as exc:
            print(f"convert_normaliser: {exc}", file=sys.stderr)
            return 2
        if json.loads(out.read_text()) != json.loads(json.dumps(state)):
            print(f"convert_normaliser: {out} does not read back equal to {pkl}", file=sys.stderr)
            return 1
        if args.remove:
            pkl.unlink()
        print(f"{pkl} -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
