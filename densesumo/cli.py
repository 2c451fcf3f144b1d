"""The ``densesumo`` command: ``train``, ``evaluate``, ``fingerprint``, ``demo``, ``plot-training``,
``sweep-mpc``, ``record``, ``train-predictor``.

A user error (a bad argument, a missing or unreadable file) prints one line and exits 2; ``--debug``
anywhere on the command line shows its traceback instead.
"""

from __future__ import annotations

import signal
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

    from densesumo.errors import Stopped, UserError

    module = importlib.import_module(commands[argv[0]])
    previous = signal.signal(signal.SIGTERM, _stop)  # a SIGTERM unwinds like Ctrl-C: workers stopped, files whole
    try:
        return int(module.main(argv[1:]) or 0)
    except UserError as exc:
        if debug:
            raise
        print(f"densesumo {argv[0]}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        if debug:
            raise
        signum = exc.signum if isinstance(exc, Stopped) else signal.SIGINT
        name = "SIGTERM" if signum == signal.SIGTERM else "Ctrl-C"
        print(f"densesumo {argv[0]}: stopped by {name}; what was finished is kept (run it again to continue)",
              file=sys.stderr)
        return 128 + int(signum)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stop(signum, frame):
    from densesumo.errors import Stopped

    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # one unwinding at a time
    raise Stopped(signum)


if __name__ == "__main__":
    sys.exit(main())
