"""Run the planecal CLI in a child process and check the reliability contract of one run.

Each run is a ``fork`` of the (warm) test process that calls ``planecal.cli.main`` (so it
costs no interpreter start and no imports), bounded by CPU time and killed past it
(``cpubound.watch``: over ``max_seconds`` of CPU, or blocked with no CPU use). A run
passes when:

- the exit code is 0 or 2 (1 only where documented: calibrate's non-convergence and
  validate's overfitting verdict), and the child was not killed;
- no traceback is printed; every stderr line is one of planecal's own (``planecal: ...``);
  a refusal (exit 2) prints exactly one line ``planecal: error: ...``;
- no Python warning reached the user (the warning rule below);
- the CPU time and the memory the run adds (``run_cli``) stay within the stated bounds;
- every input file is byte for byte unchanged;
- a refusal (exit 2, or an interruption, 130) wrote nothing: the folders of every path on
  the command line list the same files before and after (all outputs or none); no run
  leaves a temporary file behind;
- what a run wrote is read back by planecal (``exports.check_written``: RESULT.json, the
  model, the touch CSV, the exported robot file; URDF also by yourdfpy).

The warning rule. ``main()`` rewrites a Python warning that reaches it (a numpy
``RuntimeWarning``, a library's ``UserWarning``) as ``planecal: warning: ...``, so the user
sees it in planecal's words. Such a line is a bug for every input: inputs are checked
before any computing, so a numeric step never meets an overflow, a NaN or a division by
zero, and a library's own chatter is silenced where the library is called. The harness
records every warning that reaches ``main()`` (``Outcome.python_warnings``, with its class
and source line) and fails the run on any. The other ``planecal: warning:`` lines are the
command's statements about the data (a touch far from its plane, an ill-conditioned fit, a
chi-square outside its region, the guard's note): a hostile input often earns one, and they
are legitimate for any input; the harness checks only their form (one line each).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import resource
import sys
import tempfile
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path

from cpubound import IDLE_SECONDS, cpu_rlimit, watch  # tests/cpubound.py (tests/ is on sys.path)
from planecal.data.io import TMP_MARK

EXAMPLES = int(os.environ.get("PLANECAL_FUZZ_EXAMPLES", "0") or 0)
"""Examples per fuzz test (``make fuzz`` sets it); 0 = the fixed small budget of make test."""

TRACE = os.environ.get("PLANECAL_FUZZ_TRACEMALLOC", "") == "1"
"""Measure every run's memory with tracemalloc instead of its resident set (slower)."""

EXIT_1_ALLOWED = {"calibrate", "validate"}
_WARNING_TEXT = re.compile(r"\b[A-Z]\w*Warning\b|warnings\.warn|^\s*warn\(|Using different "
                           r"parsing approach|lxml|encountered in", re.M)
_OWN_LINE = re.compile(r"planecal: (error|warning|did not fit|did not converge|interrupted)"
                       r"\b")
MEMORY_HEADROOM_MB = 3072.0
"""Address space a run may add to the test process's own (RLIMIT_AS): a runaway allocation
fails with MemoryError (a finding) instead of filling a shared machine."""


def warm() -> None:
    """Import what the commands import lazily, so that the CPU and memory bounds of a run
    measure the run, not the first import of scipy, yourdfpy or matplotlib (the forked
    children inherit the imports)."""
    import importlib

    from planecal.cli import COMMANDS, build_parser

    build_parser()  # the options; the commands' run modules are imported after parsing:
    for name in COMMANDS:
        importlib.import_module(f"planecal.cli.{name.replace('-', '_')}")
    for mod in ("planecal.identification.identify", "planecal.identification.crossval",
                "planecal.identification.assemble", "planecal.output.htmlreport", "yourdfpy",
                "matplotlib.pyplot", "rosbags.rosbag1", "rosbags.rosbag2"):
        with contextlib.suppress(ImportError):
            importlib.import_module(mod)


def examples(default: int) -> int:
    return EXAMPLES or default


def puma_touch_csv(seed: int) -> str:
    """The touch CSV the fuzz and regression tests start from: 30 touches (a 4 x 5 grid and
    10 random poses) of the seed's PUMA 560 with Table 3's errors, seeded."""
    import numpy as np

    from planecal.core.problem import Touches
    from planecal.data.io import load_model, touches_to_csv
    from planecal.data.simulate import TouchPlan, simulate, true_robot

    nom = load_model("puma560")
    sim = simulate(true_robot(nom, "table3"), TouchPlan(grid=(4, 5), random=10),
                   np.random.default_rng(seed), nominal=nom)
    return touches_to_csv(Touches(theta=sim.theta_read))


def fuzz(n: int):
    """Hypothesis settings of a fuzz test: ``n`` examples in make test (derandomized, no
    database), ``PLANECAL_FUZZ_EXAMPLES`` under make fuzz; no deadline (the CPU bound of
    each run is the hang guard)."""
    from hypothesis import HealthCheck, settings

    return settings(max_examples=examples(n), deadline=None, derandomize=not EXAMPLES,
                    database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                           HealthCheck.filter_too_much,
                                           HealthCheck.function_scoped_fixture])


@dataclass
class Outcome:
    argv: list[str]
    code: int
    out: str
    err: str
    seconds: float
    """CPU time (user + system) of the run, its descendants included."""
    peak_mb: float
    killed: str | None = None
    python_warnings: list[str] = field(default_factory=list)
    """Python warnings that reached main() (each a bug, see the module)."""


def _digest(paths) -> dict[str, str | None]:
    out = {}
    for p in paths:
        p = Path(p)
        if p.is_file():
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        elif p.is_dir():
            for q in sorted(p.rglob("*")):
                if q.is_file():
                    out[str(q)] = hashlib.sha256(q.read_bytes()).hexdigest()
    return out


def _path_args(argv: list[str]) -> list[Path]:
    """Every path on a command line (an argument or a comma/'='-separated part of one)."""
    out = []
    for a in argv:
        for part in re.split(r"[,=]", a):
            if os.sep in part:
                out.append(Path(part))
    return out


def _watched(argv: list[str], extra=()) -> list[Path]:
    """The folders whose listing a refusal must leave unchanged: for each path on the
    command line, its first existing ancestor, and the path itself if it is a folder."""
    dirs: list[Path] = []
    for p in [*_path_args(argv), *map(Path, extra)]:
        q = p.parent
        while not q.is_dir() and q != q.parent:
            q = q.parent
        for d in (q, p):
            if d.is_dir() and d not in dirs and d != Path("/") and not str(d).startswith(
                    "/dev"):
                dirs.append(d)
    return dirs


def _listing(dirs: list[Path], recurse: set[Path]) -> dict[str, tuple]:
    """(kind, size, mtime, inode) of every entry of ``dirs`` (recursively below the
    folders named on the command line)."""
    out: dict[str, tuple] = {}
    for d in dirs:
        try:
            entries = list(d.rglob("*") if d in recurse else d.iterdir())
        except OSError:
            continue
        for e in entries:
            try:
                st = e.lstat()
            except OSError:
                continue
            kind = "dir" if e.is_dir() and not e.is_symlink() else "file"
            out[str(e)] = (kind, 0, 0, 0) if kind == "dir" else (
                kind, st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def _child(argv: list[str], trace: bool | None, result: str, out: str, err: str,
           cpu_limit: float) -> None:
    """The forked child: run main(argv) with stdout/stderr in files; never returns."""
    try:
        os.setpgid(0, 0)
        cpu_rlimit(cpu_limit)
        with contextlib.suppress(ValueError, OSError):
            vm = _vm_size_mb()
            if vm:
                lim = int((vm + MEMORY_HEADROOM_MB) * 2**20)
                resource.setrlimit(resource.RLIMIT_AS, (lim, lim))
        for fd, path in ((1, out), (2, err)):
            f = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
            os.dup2(f, fd)
            os.close(f)
        # the real process's stream settings: stdout strict, stderr backslashreplace
        sys.stdout = open(1, "w", encoding="utf-8", errors="strict", buffering=1,
                          closefd=False)
        sys.stderr = open(2, "w", encoding="utf-8", errors="backslashreplace", buffering=1,
                          closefd=False)
        import planecal.cli as cli

        python_warnings: list[str] = []
        own = cli.user_warnings

        def recording(caught):  # the Python warnings that reached main()
            python_warnings.extend(
                f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})"
                for w in caught if not issubclass(w.category, DeprecationWarning
                                                  | PendingDeprecationWarning))
            return own(caught)

        cli.user_warnings = recording
        rss0 = _rss_start() if trace is None else 0.0
        if trace:
            tracemalloc.start()
        try:
            code = cli.main(argv)
        except SystemExit as e:  # argparse --help and the like
            code = e.code if isinstance(e.code, int) else 2
        except BaseException as e:  # noqa: BLE001 - any escape is a finding
            import traceback

            sys.stderr.write("Traceback (escaped main):\n" + "".join(
                traceback.format_exception(e)))
            code = -1
        peak = tracemalloc.get_traced_memory()[1] if trace else \
            (max(_status_kb("VmHWM") * 1024 - rss0, 0.0) if trace is None else 0)
        for s in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                s.flush()
        with open(result, "w") as fh:
            json.dump({"code": int(code), "peak": peak,
                       "python_warnings": python_warnings}, fh)
    except BaseException:  # noqa: BLE001 - the parent reports the missing result
        pass
    finally:
        os._exit(0)


def _status_kb(key: str) -> float:
    """A field of /proc/self/status in kB (0 where there is none)."""
    with contextlib.suppress(OSError, ValueError):
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(key + ":"):
                return float(line.split()[1])
    return 0.0


def _rss_start() -> float:
    """Reset the child's peak RSS to its current RSS (``clear_refs`` 5) and return that
    RSS in bytes: the peak at the end minus it is what the run added."""
    with contextlib.suppress(OSError):
        Path("/proc/self/clear_refs").write_text("5")
    return _status_kb("VmRSS") * 1024


def _vm_size_mb() -> float | None:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmSize:"):
                return float(line.split()[1]) / 1024
    except OSError:
        pass
    return None


def run_cli(argv: list[str], inputs=(), *, max_seconds: float = 30.0,
            max_mb: float = 500.0, trace: bool | None = None, extra_codes=(), watch_dirs=(),
            parse_outputs: bool = True, idle_seconds: float = IDLE_SECONDS) -> Outcome:
    """Run ``planecal ARGV`` in a forked child; check it (``check``) and return what it did.

    ``max_seconds`` bounds the run's CPU time (the child is killed past it, and the run
    fails); ``max_mb`` the memory the run added. ``trace``: None (default) measures it as
    the growth of the child's peak resident set over its RSS at the fork (cheap; the
    ``TRACE`` environment setting turns it into tracemalloc); True traces it with
    tracemalloc (Python objects and numpy arrays, about three times the run's CPU time);
    False does not measure it. ``watch_dirs``: more folders a refusal must leave unchanged.
    ``idle_seconds``: a child that uses no CPU this long is blocked (killed, failed)."""
    argv = [str(a) for a in argv]
    if trace is None and TRACE:
        trace = True
    before = _digest(inputs)
    dirs = _watched(argv, watch_dirs)
    recurse = {p for p in _path_args(argv) if p.is_dir()}
    listing = _listing(dirs, recurse)
    work = Path(tempfile.mkdtemp(prefix="planecal-run-"))
    files = [str(work / n) for n in ("result.json", "out", "err")]
    for f in files[1:]:
        Path(f).touch()
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        _child(argv, trace, *files, max_seconds)
    with contextlib.suppress(OSError):
        os.setpgid(pid, pid)
    w = watch(pid, cpu_limit=max_seconds, idle_seconds=idle_seconds, group=True)
    out = Path(files[1]).read_text(encoding="utf-8", errors="replace")
    err = Path(files[2]).read_text(encoding="utf-8", errors="replace")
    try:
        res = json.loads(Path(files[0]).read_text())
    except (OSError, ValueError):
        res = {"code": -9, "peak": 0, "python_warnings": []}
        if w.killed is None:
            err += f"\n(the child died without a result: exit {w.returncode})"
    finally:
        for f in files:
            with contextlib.suppress(OSError):
                os.unlink(f)
        with contextlib.suppress(OSError):
            work.rmdir()
    o = Outcome(argv, int(res["code"]), out, err, w.cpu_seconds, res["peak"] / 2**20,
                w.killed, list(res["python_warnings"]))
    after = _digest(before.keys())
    changed = [p for p, h in before.items() if after.get(p) != h]
    assert not changed, f"inputs changed: {changed} by {argv}"
    check(o, max_seconds=max_seconds, max_mb=max_mb, extra_codes=extra_codes)
    new = _listing(dirs, recurse)
    what = f"planecal {' '.join(a[:80] for a in argv)}"
    temps = sorted(p for p in set(new) - set(listing) if TMP_MARK in Path(p).name)
    assert not temps, f"{what}: temporary files left behind: {temps}"
    if o.code in (2, 130):
        added = sorted(set(new) - set(listing))
        changed_files = sorted(p for p in set(new) & set(listing) if new[p] != listing[p])
        removed = sorted(set(listing) - set(new))
        assert not (added or changed_files or removed), (
            f"{what}: exit {o.code} but wrote: new {added}, changed {changed_files}, "
            f"removed {removed}\n{o.err[-1000:]}")
    if parse_outputs and o.code in (0, 1):
        from exports import check_written

        check_written(argv, o)
    return o


def check(o: Outcome, *, max_seconds: float, max_mb: float, extra_codes=()) -> None:
    what = f"planecal {' '.join(a[:80] for a in o.argv)}"
    assert o.killed is None, f"{what}: killed: {o.killed}\n{o.err[-2000:]}"
    allowed = {0, 2, *extra_codes} | ({1} if o.argv and o.argv[0] in EXIT_1_ALLOWED else set())
    assert o.code in allowed, f"{what}: exit {o.code}\n{o.err[-3000:]}"
    assert "Traceback" not in o.err and "Traceback" not in o.out, f"{what}:\n{o.err[-3000:]}"
    lines = o.err.splitlines()
    if o.code == 2:
        assert len(lines) == 1, f"{what}: exit 2 with {len(lines)} lines:\n{o.err[-2000:]}"
        assert lines[0].startswith("planecal: error: "), f"{what}: {lines[0]}"
    stray = [ln for ln in lines if not _OWN_LINE.match(ln)]
    assert not stray, f"{what}: stderr lines that are not planecal's own: {stray[:5]}"
    assert not o.python_warnings, (f"{what}: Python warnings reached main() (a bug for any "
                                   f"input, see harness.py):\n" + "\n".join(o.python_warnings))
    assert not _WARNING_TEXT.search(o.err), f"{what}: Python warning text:\n{o.err[-2000:]}"
    assert o.seconds <= max_seconds, f"{what}: {o.seconds:.1f} s CPU > {max_seconds} s"
    assert o.peak_mb <= max_mb, f"{what}: {o.peak_mb:.0f} MB traced > {max_mb} MB"
