"""Benchmark: the default Motoman calibration (MAP, tolerance prior, guard included).

`python benchmarks/motoman_default.py` (needs ../shared/data/motoman). Target (issue 13):
under 3 s. Prints the median of 5 runs and the load average.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

from planecal.data.io import load_robot, read_touch_files
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "motoman"


def main() -> None:
    if not DATA.is_dir():
        print(f"skipped: the Motoman data is not at {DATA}")
        return
    files = [str(DATA / f"{p}_{k}_run1.csv") for p in ("wall", "table_high", "table_low")
             for k in ("grid", "spin")]
    robot = load_robot("motoman_right")
    touches, _ = read_touch_files(files, robot.n_joints)
    calibrate(robot, touches, CalibrationOptions(auto_fix=True))  # warm-up
    times, cpu = [], []
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        calibrate(robot, touches, CalibrationOptions(auto_fix=True))
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    print(f"default Motoman calibration (351 touches, guard and prior-data conflict weighting "
          f"included): median {statistics.median(times):.3f} s wall over 5 runs (min "
          f"{min(times):.3f}, max {max(times):.3f}), {statistics.median(cpu):.3f} s CPU; "
          f"target < 3 s; load average {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
