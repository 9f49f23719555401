"""Run the planecal CLI in-process and check the reliability contract of one run.

A run passes when: the exit code is 0 or 2 (1 only where documented: calibrate's
non-convergence and validate's overfitting verdict), no traceback is printed, a refusal
(exit 2) prints exactly one line ``planecal: error: ...`` on stderr, no Python warning
text leaks, the wall time and the traced memory stay within the stated bounds, and every
input file is byte-for-byte unchanged.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import re
import time
import tracemalloc
from dataclasses import dataclass
from pathlib import Path

from planecal.cli import main

EXAMPLES = int(os.environ.get("PLANECAL_FUZZ_EXAMPLES", "0") or 0)
"""Examples per fuzz test (``make fuzz`` sets it); 0 = the fixed small budget of make test."""

EXIT_1_ALLOWED = {"calibrate", "validate"}
_WARNING_TEXT = re.compile(r"\b[A-Z]\w*Warning\b|warnings\.warn|^\s*warn\(|Using different "
                           r"parsing approach|lxml|encountered in", re.M)


def warm() -> None:
    """Import what the commands import lazily, so that the time and memory bounds of a run
    measure the run, not the first import of scipy, yourdfpy or matplotlib."""
    import importlib

    from planecal.cli import build_parser

    build_parser()
    for mod in ("planecal.identification.identify", "planecal.identification.crossval",
                "planecal.identification.assemble", "planecal.output.htmlreport", "yourdfpy",
                "matplotlib.pyplot"):
        with contextlib.suppress(ImportError):
            importlib.import_module(mod)


def examples(default: int) -> int:
    return EXAMPLES or default


@dataclass
class Outcome:
    argv: list[str]
    code: int
    out: str
    err: str
    seconds: float
    peak_mb: float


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


def run_cli(argv: list[str], inputs=(), *, max_seconds: float = 30.0,
            max_mb: float = 500.0, trace: bool = True, extra_codes=()) -> Outcome:
    """Run ``planecal ARGV`` in-process; return what it did (checks in ``check``).

    ``trace``: measure the peak memory with tracemalloc (numpy arrays included); off for
    matplotlib-heavy runs, where tracing triples the time."""
    argv = [str(a) for a in argv]
    before = _digest(inputs)
    out, err = io.StringIO(), io.StringIO()
    if trace:
        tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as e:  # argparse --help and the like
                code = e.code if isinstance(e.code, int) else 2
            except BaseException as e:  # noqa: BLE001 - any escape is a finding
                import traceback

                err.write("Traceback (escaped main):\n" + "".join(
                    traceback.format_exception(e)))
                code = -1
    finally:
        seconds = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1] if trace else 0
        if trace:
            tracemalloc.stop()
    o = Outcome(argv, int(code), out.getvalue(), err.getvalue(), seconds, peak / 2**20)
    after = _digest(before.keys())
    changed = [p for p, h in before.items() if after.get(p) != h]
    assert not changed, f"inputs changed: {changed} by {argv}"
    check(o, max_seconds=max_seconds, max_mb=max_mb, extra_codes=extra_codes)
    return o


def check(o: Outcome, *, max_seconds: float, max_mb: float, extra_codes=()) -> None:
    what = f"planecal {' '.join(a[:80] for a in o.argv)}"
    allowed = {0, 2, *extra_codes} | ({1} if o.argv and o.argv[0] in EXIT_1_ALLOWED else set())
    assert o.code in allowed, f"{what}: exit {o.code}\n{o.err[-3000:]}"
    assert "Traceback" not in o.err and "Traceback" not in o.out, f"{what}:\n{o.err[-3000:]}"
    if o.code == 2:
        lines = o.err.splitlines()
        assert len(lines) == 1, f"{what}: exit 2 with {len(lines)} lines:\n{o.err[-2000:]}"
        assert lines[0].startswith("planecal: error: "), f"{what}: {lines[0]}"
    assert not _WARNING_TEXT.search(o.err), f"{what}: Python warning text:\n{o.err[-2000:]}"
    assert o.seconds <= max_seconds, f"{what}: {o.seconds:.1f} s > {max_seconds} s"
    assert o.peak_mb <= max_mb, f"{what}: {o.peak_mb:.0f} MB traced > {max_mb} MB"
