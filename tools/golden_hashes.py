#!/usr/bin/env python3
"""Print the golden trajectory hashes (``densesumo.golden``) of this checkout, or check them.

    python tools/golden_hashes.py            # print them as JSON
    python tools/golden_hashes.py --check    # compare with tests/golden_hashes.json; exit 1 on a difference

A refactor keeps every hash; a change of the benchmark changes them (and ``densesumo.BENCHMARK_VERSION``):
then write the new ones with ``--write`` and say why in the commit and the CHANGELOG.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from densesumo import BENCHMARK_VERSION
from densesumo.golden import all_hashes

EXPECTED = Path(__file__).resolve().parent.parent / "tests" / "golden_hashes.json"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    g = p.add_mutually_exclusive_group()
    g.add_argument("--check", action="store_true", help=f"compare with {EXPECTED.name}")
    g.add_argument("--write", action="store_true", help=f"replace {EXPECTED.name} with this checkout's hashes")
    args = p.parse_args(argv)
    got = all_hashes(progress=lambda line: print(line, file=sys.stderr, flush=True))
    doc = {"benchmark_version": BENCHMARK_VERSION, "hashes": got}
    if args.write:
        from densesumo.atomic import write_text

        write_text(EXPECTED, json.dumps(doc, indent=2) + "\n")
        print(f"wrote {EXPECTED}")
        return 0
    if args.check:
        want = json.loads(EXPECTED.read_text())["hashes"]
        bad = [k for k in want if got.get(k) != want[k]]
        for k in bad:
            print(f"{k}: expected {want[k]}, got {got.get(k)}")
        print("all golden hashes equal" if not bad else f"{len(bad)} of {len(want)} differ")
        return 1 if bad else 0
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
