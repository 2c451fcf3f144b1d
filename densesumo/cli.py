"""The ``densesumo`` command: ``train``, ``evaluate``, ``demo``, ``plot-training``."""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    commands = {
        "train": "training.train",
        "evaluate": "densesumo.evaluation.cli",
        "demo": "densesumo.demo",
        "plot-training": "training.plot",
        "sweep-mpc": "densesumo.baselines.sweep",
        "fingerprint": "densesumo.fingerprint",
    }
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        print("usage: densesumo {" + ",".join(commands) + "} [options]   (densesumo COMMAND --help)")
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    import importlib

    module = importlib.import_module(commands[argv[0]])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    sys.exit(main())
