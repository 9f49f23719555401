"""The ``planecal`` command line.

Each subcommand has two modules: its options, ``planecal.cli.parsers.<name>`` with ``HELP``
and ``add_arguments(parser)`` (argparse and numpy-free constants only), and its run,
``planecal.cli.<name>`` with ``run(args) -> int`` (the library calls and the printing).
``planecal --help`` imports no command module; ``planecal COMMAND --help`` and a usage
error import only that command's options, so neither pays for numpy, scipy or the
pipeline; the run module is imported once the arguments are parsed. A user mistake
(``PlanecalError``) prints one line on stderr and exits 2; Ctrl-C exits 130 and leaves
earlier outputs intact. A command's outputs are written all together at its end, or none
of them (``planecal.data.io.output_set``): a run that refuses leaves no new file.
"""

from __future__ import annotations

import os

# One BLAS thread per process: the problems are small (tens of columns), and threaded BLAS
# on a busy machine costs more than it gains (benchmarks/RESULTS.md). Set before numpy is
# imported; a user's own setting wins.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import atexit  # noqa: E402
import gc  # noqa: E402
import importlib  # noqa: E402
import re  # noqa: E402
import signal  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import warnings  # noqa: E402
from typing import NoReturn  # noqa: E402

from planecal import __version__  # noqa: E402
from planecal.errors import PlanecalError  # noqa: E402

DESCRIPTION = """\
Kinematic calibration of serial robots from plane touches (Ikits & Hollerbach 1997): the
probe touches one or several planes, the joint readings are recorded, and the robot's
parameters are fitted so that every touch lies on its plane. Any robot: a built-in
(puma560, ur5, kuka_kr16, motoman_right, puma560_dh), a standard/modified DH table or a
URDF (YAML description), or an identification model. Lengths in mm, angles in degrees.

typical use:
  planecal plan --robot ROBOT --planes planes.yaml --count 40 --out plan.csv
  (teach the robot the planned touches, record the joint readings in touches.csv)
  planecal calibrate --robot ROBOT --data touches.csv --out result.json --export cal.yaml
"""

COMMANDS: dict[str, str] = {  # name -> one line for 'planecal --help' (details: its HELP)
    "simulate": "simulate plane touches of a true robot (any robot, planes in its base frame)",
    "calibrate": "calibrate a robot from plane touches",
    "demo": "simulate and calibrate the seed paper's PUMA 560 experiment",
    "montecarlo": "Monte Carlo of simulate -> calibrate: bias, std, coverage per method",
    "report": "write the HTML report (and PNGs) of a calibration RESULT.json",
    "crosscheck": "compare two models by pairwise tip distances at the same readings",
    "observability": "observability, identifiability and predicted std of a touch set",
    "posestudy": "pose study (paper Figure 3): NAI of random subsets of touch poses",
    "select": "choose N touch poses out of candidates (a touch CSV or generated)",
    "plan": "propose N touch poses to teach, on one or several planes (any robot)",
    "paper": "reproduce the seed paper's tables and figures in simulation",
    "validate": "cross-validate a calibration: leave one plane out, run against run",
    "accuracy": "3-D accuracy of robot models against external points",
    "touches-from-bag": "touch CSV from a ROS 1 or ROS 2 bag (trigger, force edge or rest)",
}


_FLAGS = {"fixed": "--fix", "reference": "--reference-plane", "parallel": "--parallel",
          "outliers": "--outliers", "method": "--method", "separations": "--separation",
          "ur_hash": "--ur-hash",
          "count": "--count", "index": "--index"}
_PLAIN = {"separations": "--separation", "plane_sigma": "--plane-noise-mm",
          "point_sigma": "--point-noise-mm", "joint_sigma": "--joint-noise-mrad",
          "prior_std": "--prior-std"}


def cli_wording(message: str) -> str:
    """A library message in the command line's terms.

    The library names its options as ``CalibrationOptions`` fields ("option fixed=a2",
    "option plane_sigma"); the command line says "--fix a2", "--plane-noise-mm".
    """
    def flag(m: re.Match[str]) -> str:
        name, value = m.group(1), m.group(2)
        if value is not None and name in _FLAGS:
            return f"{_FLAGS[name]} {value}"
        if value is None and name in _PLAIN:
            return _PLAIN[name]
        return m.group(0)

    return re.sub(r"option ([a-z_]+)(?:=([^\s,;:)]+(?:\.\.\.)?))?", flag, message)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2, like every user mistake
        self.exit(2, f"planecal: error: {message} (see '{self.prog} --help')\n")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with ``command`` only that command's options module is imported (and
    none for an unknown one or ''), without it every command's. No run module is imported."""
    parser = _Parser(prog="planecal", description=DESCRIPTION,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"planecal {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, line in COMMANDS.items():
        if command is not None and name != command:
            sub.add_parser(name, help=line)
            continue
        module = name.replace("-", "_")
        options = importlib.import_module(f"planecal.cli.parsers.{module}")
        p = sub.add_parser(name, help=line, description=options.HELP)
        options.add_arguments(p)
        _show_defaults(p)
        p.set_defaults(_module=f"planecal.cli.{module}")  # its run, imported by main()
    return parser


def _show_defaults(p: argparse.ArgumentParser) -> None:
    """Every option's help says its default (appended where the help does not already)."""
    for act in p._actions:
        if (act.help == argparse.SUPPRESS or act.default is None or act.default is False
                or act.default == argparse.SUPPRESS):
            continue
        if "default" not in (act.help or ""):
            act.help = f"{act.help or ''} (default {act.default})".strip()


def _command_of(argv: list[str]) -> str:
    """The subcommand named in ``argv`` ('' when none is)."""
    return next((a for a in argv if not a.startswith("-")), "") if argv else ""


def main(argv: list[str] | None = None) -> int:
    """Run ``planecal`` with ``argv`` (default: the command line) and return its exit code."""
    return _main(argv)


def command() -> NoReturn:
    """The ``planecal`` console script: ``main()`` on the command line, in a process of its
    own, which ends at once when the run is done (``_exit_without_teardown``)."""
    gc.disable()  # until the command's modules are imported: see _freeze_imports
    rc = _main(None, freeze=True)
    _exit_without_teardown(rc)
    sys.exit(rc)


def _freeze_imports() -> None:
    """The command's process, once its run module is imported: the cyclic garbage collector
    back on, with every object so far (the modules: numpy, planecal; alive until the process
    ends, never garbage) moved out of its reach (``gc.freeze``), so that its collections
    during the run walk only the run's own objects (tens of ms less in a small run)."""
    gc.freeze()
    gc.enable()


def _exit_without_teardown(rc: int) -> None:
    """End the process with ``rc`` now: stdout and stderr flushed, the atexit handlers run
    (logging, temporary directories, multiprocessing, coverage), but not the interpreter's
    teardown of every module and object, which takes 0.1-0.15 s once scipy is loaded
    (benchmarks/RESULTS.md) and has nothing left to do: every output is written and closed
    by then (``output_set``). Left to Python (a return) when another thread still runs, when
    a flush fails (a closed pipe), under a profiler or tracer (cProfile, a debugger) and with
    ``python -i``, so those keep Python's own handling."""
    run_exitfuncs = getattr(atexit, "_run_exitfuncs", None)
    if (run_exitfuncs is None or threading.active_count() > 1 or sys.flags.interactive
            or sys.getprofile() is not None or sys.gettrace() is not None):
        return
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        return
    os._exit(rc)


def _main(argv: list[str] | None, freeze: bool = False) -> int:
    parser = build_parser(_command_of(list(sys.argv[1:] if argv is None else argv)))
    try:
        args = parser.parse_args(argv)
    except SystemExit as err:  # argparse: --help (0) or a usage error (2, one line)
        return int(err.code or 0) if isinstance(err.code, int | None) else 2
    args._argv = list(sys.argv[1:] if argv is None else argv)
    # the command's run module, only now that the arguments parsed: '--help' and a usage
    # error never import the library (numpy, scipy, the pipeline)
    run = importlib.import_module(args._module).run
    if freeze:
        _freeze_imports()
    if argv is None:  # the real command: SIGTERM unwinds like Ctrl-C (temp files removed)
        _terminate_as_interrupt()
    # every output of the command, or none (issue 26): at module top the import would cost
    # 'planecal --help' numpy; the command's run module imports it anyway
    from planecal.data.io import output_set

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with output_set():
                rc = int(run(args) or 0)
        except PlanecalError as err:
            print(f"planecal: error: {cli_wording(' '.join(str(err).split()))}",
                  file=sys.stderr)  # one line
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
    command()
