"""The ``planecal`` command. Thin: parses options, calls the library, prints.

Each subcommand lives in its own module ``planecal.cli.<name>`` with ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``. A user mistake (``PlanecalError``)
prints one line on stderr and exits 2; Ctrl-C exits 130 and leaves earlier outputs intact.
"""

from __future__ import annotations

import os

# One BLAS thread per process: the problems are small (tens of columns), and threaded BLAS
# on a busy machine costs more than it gains (benchmarks/RESULTS.md). Set before numpy is
# imported; a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import sys  # noqa: E402
import warnings  # noqa: E402

from planecal import __version__  # noqa: E402
from planecal.errors import PlanecalError  # noqa: E402

COMMANDS = ("simulate", "calibrate", "demo", "montecarlo", "report", "crosscheck",
            "observability", "posestudy", "select", "plan", "paper", "validate")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, like every user mistake
        self.exit(2, f"planecal: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="planecal", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"planecal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        mod = importlib.import_module(f"planecal.cli.{name.replace('-', '_')}")
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as err:  # argparse: --help (0) or a usage error (2, one line)
        return int(err.code or 0) if isinstance(err.code, int | None) else 2
    args._argv = list(sys.argv[1:] if argv is None else argv)
    if argv is None:  # the real command: SIGTERM unwinds like Ctrl-C (temp files removed)
        _terminate_as_interrupt()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            rc = int(args._run(args) or 0)
        except PlanecalError as err:
            print(f"planecal: error: {' '.join(str(err).split())}", file=sys.stderr)  # one line
            return 2  # exactly one line: warnings of a refused run are not shown
        except KeyboardInterrupt:
            print("planecal: interrupted; earlier outputs are left as they were",
                  file=sys.stderr)
            return 130
    for line in user_warnings(caught):
        print(line, file=sys.stderr)
    return rc


_NUMERIC = {"overflow": "a number too large (overflow)",
            "invalid value": "an undefined value (NaN)",
            "divide by zero": "a division by zero", "underflow": "a number too small"}


def _terminate_as_interrupt() -> None:
    import signal
    import threading

    def handler(signum, frame):
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, handler)


def user_warnings(caught: list) -> list[str]:
    """Python warnings of a finished run (numpy, matplotlib, yourdfpy, ...) as one
    ``planecal: warning:`` line per kind, in words a user can act on."""
    kinds: dict[str, int] = {}
    for w in caught:
        if issubclass(w.category, DeprecationWarning | PendingDeprecationWarning):
            continue
        msg = " ".join(str(w.message).split())[:160]
        kind = next((k for k in _NUMERIC if k in msg), None)
        if issubclass(w.category, RuntimeWarning) and kind:
            msg = (f"a numeric step met {_NUMERIC[kind]}; the numbers of this run may be "
                   "unreliable: check the inputs for extreme or repeated values")
        else:  # another library's warning: its text, without the Python warning class
            msg = f"{w.category.__name__.removesuffix('Warning').lower() or 'note'}: {msg}"
        kinds[msg] = kinds.get(msg, 0) + 1
    return [f"planecal: warning: {m}" + (f" ({n} times)" if n > 1 else "")
            for m, n in kinds.items()]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
