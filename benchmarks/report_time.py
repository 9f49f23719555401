"""Benchmark: generating the HTML report of the Motoman case (issue 24: under 1.5 s).

`python benchmarks/report_time.py [--rounds 5]` (the Motoman case needs
../shared/data/motoman, else the demo's RESULT.json is used). The RESULT.json is made once
(`calibrate --points` with the visible Leica points, not timed); then each round times

- `planecal report RESULT.json --out DIR` as a fresh process (what a user waits for:
  interpreter start, imports, figures, HTML; wall clock and the child's CPU time), and
- `htmlreport.write_report` in this process once its imports are loaded (figures + HTML).

Prints the median, min and max of each over the rounds and the load average per round.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from scale import user_env  # benchmarks/scale.py: the timed child runs as a user's shell

from planecal.cli import main as planecal
from planecal.output.htmlreport import write_report

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / ".." / "shared" / "data" / "motoman"
TARGET_S = 1.5


def result_json(work: Path) -> tuple[Path, str]:
    """A RESULT.json to report on (not timed) and what it is."""
    out = work / "RESULT.json"
    if DATA.is_dir():
        run1 = [DATA / f"{p}_{k}_run1.csv" for p in ("wall", "table_high", "table_low")
                for k in ("grid", "spin")]
        leica = [DATA / "leica" / f"{p}_grid_run{r}_leica.csv" for p in ("table_high", "wall")
                 for r in (1, 2)]
        assert planecal(["calibrate", "--robot", "motoman_right", "--reference-plane", "wall",
                         "--auto-fix", "--data", ",".join(map(str, run1)),
                         "--points", ",".join(map(str, leica)), "--out", str(out),
                         "--quiet"]) == 0
        return out, "Motoman, 351 touches, 98 Leica points"
    assert planecal(["demo", "--out", str(work / "demo"), "--quiet"]) == 0
    return work / "demo" / "RESULT.json", "the demo (no ../shared/data/motoman here)"


def cold(result: Path, out: Path) -> tuple[float, float]:
    """(wall s, CPU s) of one `planecal report` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([str(Path(sys.executable).with_name("planecal")), "report", str(result),
                    "--out", str(out), "--quiet"], check=True, env=user_env())
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def stats(v: list[float]) -> str:
    return f"median {statistics.median(v):.3f} s (min {min(v):.3f}, max {max(v):.3f})"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        result, what = result_json(work)
        doc = json.loads(result.read_text())
        write_report(doc, work / "warm")  # warm-up: matplotlib and its font cache loaded
        walls, cpus, warms = [], [], []
        for k in range(args.rounds):
            load = os.getloadavg()[0]
            w, c = cold(result, work / f"cold{k}")
            t0 = time.perf_counter()
            write_report(doc, work / f"warm{k}")
            warms.append(time.perf_counter() - t0)
            walls.append(w)
            cpus.append(c)
            print(f"round {k + 1}: planecal report {w:.3f} s wall, {c:.3f} s CPU; "
                  f"write_report in-process {warms[-1]:.3f} s; load average {load:.2f}")
    print(f"report of {what}:")
    print(f"  planecal report (fresh process), wall: {stats(walls)}; target < {TARGET_S} s: "
          f"{'met' if statistics.median(walls) < TARGET_S else 'MISSED'}")
    print(f"  planecal report (fresh process), CPU:  {stats(cpus)}")
    print(f"  write_report in-process (imports loaded): {stats(warms)}")
    print(f"  load average now {os.getloadavg()[0]:.2f} (2 cores shared: timings are noisy)")


if __name__ == "__main__":
    main()
