"""Helpers for the peer scripts (run with .venv-peers/bin/python, never imported by planecal).

A peer script either runs on its own (``--repeat N``: warm-up, N timed runs of every
configuration, one JSON line each) or, with ``--serve``, as a server that ``compare.py``
drives round by round (so that planecal and the peers are timed interleaved): one command a
line on stdin, one JSON line back on stdout:

    run <config>      -> {"t": seconds}     one timed calibration (the first is a warm-up)
    result <config>   -> the configuration's result (fit, predictions, timing notes)
    quit
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from shared_case import DATA_FILE, load_case  # noqa: E402,F401


def time_runs(fn, repeat: int) -> tuple[list[float], object]:
    """Warm-up call, then ``repeat`` timed calls; returns (seconds, last result)."""
    out = fn()
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return times, out


def serve(configs: dict, repeat: int | None = None, once: str | None = None) -> None:
    """Run the configurations ``{name: (calibrate, report)}``: ``calibrate()`` returns a fit,
    ``report(fit)`` the JSON-ready result dict. See the module docstring for the protocol.
    ``once``: one calibration of that configuration, no warm-up, nothing printed but
    ``{"t": seconds}`` (the whole-process comparison times the process around it)."""
    last: dict = {}
    if once is not None:
        with contextlib.redirect_stdout(io.StringIO()):
            t = time.perf_counter()
            configs[once][0]()
            t = time.perf_counter() - t
        emit({"t": t})
        return

    def run(name: str) -> float:
        with contextlib.redirect_stdout(io.StringIO()):  # stdout is the protocol
            t = time.perf_counter()
            last[name] = configs[name][0]()
            return time.perf_counter() - t

    if repeat is not None:  # stand-alone: warm-up, then repeat timed runs per config
        for name in configs:
            run(name)
            times = [run(name) for _ in range(repeat)]
            emit(dict(configs[name][1](last[name]), times_s=times, config=name))
        return
    emit({"ready": list(configs)})  # in the script's order
    for line in sys.stdin:
        cmd, _, name = line.strip().partition(" ")
        if cmd == "run":
            emit({"t": run(name)})
        elif cmd == "result":
            emit(dict(configs[name][1](last[name]), config=name))
        elif cmd == "quit":
            break
        sys.stdout.flush()


def emit(result: dict) -> None:
    """Print the result as one JSON line (the only thing on stdout)."""
    def conv(o):
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, np.generic):
            return o.item()
        raise TypeError(type(o))
    sys.stdout.write(json.dumps(result, default=conv) + "\n")
    sys.stdout.flush()
