"""The ``densesumo`` command: ``train``, ``evaluate``, ``fingerprint``, ``demo``, ``plot-training``,
``sweep-mpc``, ``record``, ``train-predictor``.

A user error (a bad argument, a missing or unreadable file) prints one line and exits 2; ``--debug``
anywhere on the command line shows its traceback instead.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    commands = {
        "train": "training.train",
        "evaluate": "densesumo.evaluation.cli",
        "demo": "densesumo.demo",
        "plot-training": "training.plot",
        "sweep-mpc": "densesumo.evaluation.sweep",
        "fingerprint": "densesumo.fingerprint",
        "record": "densesumo.evaluation.record",
        "train-predictor": "densesumo.prediction.train",
    }
    if argv and argv[0] in ("-V", "--version"):
        from densesumo import BENCHMARK_VERSION, __version__

        print(f"densesumo {__version__} (benchmark version {BENCHMARK_VERSION})")
        return 0
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in commands:
        print("usage: densesumo [--debug] [--version] {" + ",".join(commands) + "} [options]   "
              "(densesumo COMMAND --help)")
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    import importlib

    from densesumo.errors import UserError

    module = importlib.import_module(commands[argv[0]])
    try:
        return int(module.main(argv[1:]) or 0)
    except UserError as exc:
        if debug:
            raise
        print(f"densesumo {argv[0]}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
