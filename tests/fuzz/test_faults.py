"""Faults: killed runs, concurrent runs, hostile report fields (issue 17, item 7).

- A run killed with SIGKILL at many moments leaves each output old-and-whole or
  new-and-whole (byte-identical to the previous file or to an uninterrupted run with the
  same seed). SIGKILL cannot be caught: a temp file ``.NAME.planecal-tmp-PID-XXXX`` may
  remain, and the next write of NAME removes it (checked here).
- Two runs writing the same --out leave one of the two whole files, never a mix.
- Every text of a RESULT.json is HTML-escaped in the report.

``PLANECAL_FAULT_KILLS`` sets the number of kill moments (``make fuzz`` raises it). The
moments are points in the child's CPU time (``cpubound.signal_at_cpu``: a fraction of an
uninterrupted run's CPU time), not in wall time, so that they fall at the same points of the
run however loaded the machine is; every wait is bounded by CPU time, never by wall time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from harness import EXAMPLES

import cpubound

KILLS = int(os.environ.get("PLANECAL_FAULT_KILLS", "4"))
SRC = str(Path(__file__).resolve().parents[2] / "src")
OUTPUTS = ("t.csv", "true.yaml")


def _argv(d: Path, seed: int) -> list[str]:
    return [sys.executable, "-c", "import sys; from planecal.cli import main; sys.exit(main())",
            "simulate", "--robot", "puma560", "--grid", "6x8", "--random", "10", "--seed",
            str(seed), "--out", str(d / "t.csv"), "--true-out", str(d / "true.yaml")]


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env


CPU_LIMIT = 120.0
"""CPU seconds any one run of these tests may use (a hang bound; a run takes 1-5 s)."""


def _run(d: Path, seed: int) -> float:
    """Run simulate; return its CPU time (s)."""
    return cpubound.run(_argv(d, seed), cpu_limit=CPU_LIMIT, env=_env(), check=True
                        ).cpu_seconds


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """Old outputs (seed 1) and new outputs (seed 2) of uninterrupted runs, and the CPU
    time of one run."""
    old, new = tmp_path_factory.mktemp("old"), tmp_path_factory.mktemp("new")
    _run(old, 1)
    seconds = _run(new, 2)
    return ({n: (old / n).read_bytes() for n in OUTPUTS},
            {n: (new / n).read_bytes() for n in OUTPUTS}, seconds)


def test_killed_runs_leave_old_or_new_whole_outputs(reference, tmp_path):
    old, new, seconds = reference
    d = tmp_path / "out"
    d.mkdir()
    seen = set()
    for k in range(KILLS):
        for n in OUTPUTS:
            (d / n).write_bytes(old[n])
        proc = subprocess.Popen(_argv(d, 2), env=_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        # 30%..120% of a run's CPU time
        cpubound.signal_at_cpu(proc, seconds * (0.3 + 0.9 * k / max(KILLS - 1, 1)))
        cpubound.wait(proc, cpu_limit=CPU_LIMIT)
        for n in OUTPUTS:
            got = (d / n).read_bytes()
            assert got in (old[n], new[n]), f"kill {k}: {n} is neither old nor new (mixed)"
            seen.add((n, got == new[n]))
    if KILLS >= 4:  # the kill moments straddle the writes: both states were seen
        assert {new_state for _, new_state in seen} == {True, False}, seen
    # the next run removes the temp files the killed runs left behind
    _run(d, 2)
    left = [p.name for p in d.iterdir() if p.name not in OUTPUTS]
    assert left == [], left
    assert all((d / n).read_bytes() == new[n] for n in OUTPUTS)


def test_concurrent_runs_never_mix(reference, tmp_path):
    _, new, _ = reference
    d = tmp_path / "out"
    d.mkdir()
    procs = [subprocess.Popen(_argv(d, seed), env=_env(), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE) for seed in (2, 3)]
    for p in procs:
        assert cpubound.wait(p, cpu_limit=CPU_LIMIT).returncode == 0, p.stderr.read()
    other = tmp_path / "three"
    other.mkdir()
    _run(other, 3)
    for n in OUTPUTS:
        got = (d / n).read_bytes()
        assert got in (new[n], (other / n).read_bytes()), f"{n} mixes two runs"
    assert sorted(p.name for p in d.iterdir()) == sorted(OUTPUTS)  # no temp files


def test_stale_temp_of_a_dead_process_is_removed_and_live_one_kept(tmp_path):
    from planecal.data.io import TMP_MARK, write_text

    out = tmp_path / "o.txt"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".o.txt{TMP_MARK}{dead.pid}-abc"
    live = tmp_path / f".o.txt{TMP_MARK}{os.getpid()}-xyz"
    stale.write_text("half")
    live.write_text("in progress")
    write_text(out, "new\n")
    assert out.read_text() == "new\n"
    assert not stale.exists() and live.exists()


HOSTILE = '<script>alert("count")</script>'


def _walk_replace(doc, path=()):
    """Every (path) to a str/number leaf or container of a JSON document."""
    yield path
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _walk_replace(v, path + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            yield from _walk_replace(v, path + (i,))


def _set(doc, path, value):
    doc = json.loads(json.dumps(doc))
    if not path:
        return doc
    cur = doc
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = value
    return doc


def test_every_result_field_is_escaped_in_the_report(tmp_path):
    """Was: <script>alert("count")</script> written unescaped into the outlier line."""
    from harness import run_cli

    from planecal.errors import PlanecalError
    from planecal.output.htmlreport import render

    d = tmp_path
    sim = run_cli(["simulate", "--robot", "puma560", "--grid", "4x5", "--random", "10",
                   "--out", d / "t.csv"])
    assert sim.code == 0
    o = run_cli(["calibrate", "--robot", "puma560", "--data", d / "t.csv", "--fix", "a2",
                 "--plane-noise-mm", "0.25", "--outliers", "report", "--out", d / "R.json"],
                [d / "t.csv"])
    assert o.code == 0, o.err
    doc = json.loads((d / "R.json").read_text())
    doc.setdefault("outliers", {}).update({"count": 1, "touches": [
        {"index": 0, "line": 3, "residual_mm": 1.0, "normalised": 9.0, "after_mm": 0.5}]})
    doc["robot"] = "PUMA"
    paths = list(_walk_replace(doc))[1:]
    assert len(paths) > 100
    rendered = 0
    values = (HOSTILE, {HOSTILE: HOSTILE}, [HOSTILE])
    for k, path in enumerate(paths):
        # make test: every path with one of the three hostile values in turn; make fuzz
        # (PLANECAL_FUZZ_EXAMPLES set): every path with each of them
        for value in (values if EXAMPLES else values[k % 3:k % 3 + 1]):
            bad = _set(doc, path, value)
            try:
                html = render(bad, {})
            except (KeyError, TypeError, ValueError, IndexError, AttributeError,
                    PlanecalError):
                continue  # the CLI turns these into one InputError line
            rendered += 1
            # the report's own two inline scripts (the 3-D viewer's data and code) only
            assert html.count("<script") == html.count('<script type="application/json" '
                                                       'id="view3d-data">') * 2, path
            assert HOSTILE not in html, f"unescaped at {path}"
    assert rendered > len(paths) * (2 if EXAMPLES else 0.6)  # most fields render
    # the outlier count and a touch line in particular
    html = render(_set(_set(doc, ("outliers", "count"), HOSTILE),
                       ("outliers", "touches", 0, "line"), HOSTILE), {})
    assert "&lt;script&gt;alert(&quot;count&quot;)&lt;/script&gt;" in html


def test_sigterm_removes_its_temp_files(reference, tmp_path):
    """SIGTERM unwinds like Ctrl-C: outputs old or new and whole, no temp file left."""
    old, new, seconds = reference
    d = tmp_path / "out"
    d.mkdir()
    for k in range(3):
        for n in OUTPUTS:
            (d / n).write_bytes(old[n])
        proc = subprocess.Popen(_argv(d, 2), env=_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        cpubound.signal_at_cpu(proc, seconds * (0.5 + 0.25 * k), signal.SIGTERM)
        assert cpubound.wait(proc, cpu_limit=CPU_LIMIT).returncode in (0, 130,
                                                                        -signal.SIGTERM)
        for n in OUTPUTS:
            assert (d / n).read_bytes() in (old[n], new[n])
        assert sorted(p.name for p in d.iterdir()) == sorted(OUTPUTS)


# --- calibrate --out and paper, killed at many moments (issue 17: 100 each in make fuzz) ---
def _cli(*args: object) -> list[str]:
    return [sys.executable, "-c", "import sys; from planecal.cli import main; sys.exit(main())",
            *map(str, args)]


def _whole(path: Path) -> bool:
    """A complete file of its kind: JSON that parses, a PNG with its end chunk, YAML or text
    ending in a newline."""
    data = path.read_bytes()
    if path.suffix == ".json":
        try:
            json.loads(data)
        except ValueError:
            return False
        return True
    if path.suffix == ".png":
        return data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82")
    return data.endswith(b"\n")


def _kill_runs(argv: list[str], folder: Path, old: dict[str, bytes], seconds: float,
               kills: int) -> None:
    """Run ``argv`` ``kills`` times, each killed (SIGKILL) at another moment between 30% and
    120% of an uninterrupted run's CPU time ``seconds``; after each, every output is the old
    file or a whole one."""
    for k in range(kills):
        for n, b in old.items():
            (folder / n).write_bytes(b)
        proc = subprocess.Popen(argv, env=_env(), stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)
        cpubound.signal_at_cpu(proc, seconds * (0.3 + 0.9 * k / max(kills - 1, 1)))
        cpubound.wait(proc, cpu_limit=CPU_LIMIT)
        for n, b in old.items():
            got = (folder / n).read_bytes() if (folder / n).exists() else b""
            assert got == b or _whole(folder / n), f"kill {k}: {n} is neither old nor whole"


def test_killed_calibrate_leaves_old_or_whole_outputs(tmp_path):
    d = tmp_path
    for seed in (1, 2):
        cpubound.run(_cli("simulate", "--robot", "puma560", "--seed", seed, "--out",
                          d / f"t{seed}.csv"), cpu_limit=CPU_LIMIT, env=_env(), check=True)
    out = d / "out"
    out.mkdir()
    base = ["calibrate", "--robot", "puma560", "--fix", "a2", "--plane-noise-mm", "0.25",
            "--no-guard", "--out", out / "R.json", "--model-out", out / "M.yaml"]
    cpubound.run(_cli(*base, "--data", d / "t1.csv"), cpu_limit=CPU_LIMIT, env=_env(),
                 check=True)
    old = {n: (out / n).read_bytes() for n in ("R.json", "M.yaml")}
    seconds = cpubound.run(_cli(*base, "--data", d / "t2.csv"), cpu_limit=CPU_LIMIT,
                           env=_env(), check=True).cpu_seconds
    _kill_runs(_cli(*base, "--data", d / "t2.csv"), out, old, seconds, KILLS)


@pytest.mark.slow
def test_killed_paper_leaves_old_or_whole_outputs(tmp_path):
    """``planecal paper --quick`` killed at KILLS moments (``make fuzz``: 100)."""
    out = tmp_path / "paper"
    cpubound.run(_cli("paper", "--quick", "--seed", 1, "--out", out, "--quiet"),
                 cpu_limit=CPU_LIMIT, env=_env(), check=True)
    old = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert "index.md" in old and "reproduction.json" in old
    seconds = cpubound.run(_cli("paper", "--quick", "--seed", 2, "--out", out, "--quiet"),
                           cpu_limit=CPU_LIMIT, env=_env(), check=True).cpu_seconds
    _kill_runs(_cli("paper", "--quick", "--seed", 2, "--out", out, "--quiet"), out, old,
               seconds, KILLS)
