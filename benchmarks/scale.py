"""planecal at its users' scale: whole commands, each its own process (issue 25).

    python benchmarks/scale.py                      # everything: help, command, scale table
    python benchmarks/scale.py scale --sizes 1e3,1e4,1e5,1e6 --methods default,nls,ilm
    python benchmarks/scale.py help command         # the fixed costs only

Sections (each prints the load average, ``/proc/loadavg``, before every run):

- ``help``: ``planecal <command> --help`` for every subcommand: wall and CPU time of the
  process (target 0.3 s), ``rounds`` runs each, interleaved; the median and the range.
- ``command``: ``planecal calibrate`` of the paper's 120 touches (``--fix a2``, NLS, the
  guard on): cold (the first run after numba's cache was removed, i.e. the first run after
  installing) and warm (``rounds`` runs); wall, CPU, peak RSS. Target warm 0.6 s.
- ``scale``: ``planecal calibrate`` at 1e3 .. 1e6 touches with the default method (``map``
  on the UR5 description, two planes, plane noise estimated), ``nls`` and ``ilm`` (the PUMA
  560 identification model, ``--fix a2``; ILM with the simulation's noise, 0.25 mm and 0.1
  mrad, and no prior: the default 2 mm / 2 mrad prior is tighter than the seed's Table 3
  errors, and at 1e3-1e4 touches it "did not fit"); wall, CPU (user + system, of the child), peak
  RSS (``ru_maxrss``), RESULT.json size, and the fit's RMS. Targets at 1e6: default and
  NLS < 10 s and < 1 GB, ILM < 20 s.

Touch files are made once into ``benchmarks/data/scale/`` (gitignored): a seeded simulation
of 2000 touches per robot (``planecal.data.simulate`` / ``describesim``), tiled to the size
with every copy's readings jittered by N(0, 2e-5 rad) (a 1 m arm: 0.02 mm, far below the
0.25 mm plane noise; no two touches equal). The limits (touches, file size, memory, time)
are raised for these runs through their environment variables; the commands are run as a
user runs them (``.venv/bin/planecal``), the kernel left at ``auto``.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DATA = HERE / "data" / "scale"
PLANECAL = Path(sys.executable).with_name("planecal")
LIMITS = {"PLANECAL_MAX_TOUCHES": "2e6", "PLANECAL_MAX_INPUT_MB": "1000",
          "PLANECAL_MAX_MEMORY_MB": "100000", "PLANECAL_MAX_SECONDS": "100000"}
COMMANDS = ("simulate", "calibrate", "demo", "montecarlo", "report", "crosscheck",
            "observability", "posestudy", "select", "plan", "paper", "validate", "accuracy",
            "touches-from-bag")
HELP_TARGET_S = 0.3
WARM_TARGET_S = 0.6
SCALE_TARGETS = {"default": (10.0, 1024.0), "nls": (10.0, 1024.0), "ilm": (20.0, None)}


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def user_env(extra: dict | None = None) -> dict[str, str]:
    """The environment of a user's shell for a timed child: this one, with
    ``PYTHONDONTWRITEBYTECODE`` removed (this machine sets it for every process; a user's
    Python writes its bytecode caches at the first run and reads them after, and without
    them every run of the editable install recompiles planecal's sources, 0.2-0.4 s)."""
    env = {**os.environ, **(extra or {})}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def run_process(argv: list[str], env: dict | None = None) -> dict:
    """Run ``argv`` as a user's shell would (``user_env``); wall (perf_counter), CPU and
    peak RSS of the child (``wait4`` rusage)."""
    with tempfile.TemporaryFile() as err:
        t = time.perf_counter()
        proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err,
                                env=user_env(env))
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t
        proc.returncode = os.waitstatus_to_exitcode(status)
        err.seek(0)
        text = err.read().decode(errors="replace")
    return {"wall": wall, "cpu": usage.ru_utime + usage.ru_stime,
            "rss_mb": usage.ru_maxrss / 1024, "rc": proc.returncode, "stderr": text,
            "load": loadavg()}


def fmt_s(v: float) -> str:
    return f"{v:.2f} s" if v >= 0.995 else f"{v * 1e3:.0f} ms"


# ---------------------------------------------------------------------------------------
# help and the small command
# ---------------------------------------------------------------------------------------
def section_help(rounds: int) -> list[str]:
    times: dict[str, list[dict]] = {c: [] for c in COMMANDS}
    loads = []
    for _ in range(rounds):
        loads.append(loadavg())
        for c in COMMANDS:
            times[c].append(run_process([str(PLANECAL), c, "--help"]))
    out = [f"help: planecal COMMAND --help, {rounds} interleaved rounds; load average per round: "
           + "; ".join(loads),
           f"{'command':>18} {'wall median':>12} {'wall range':>18} {'cpu median':>11}  "
           f"target {HELP_TARGET_S:g} s (wall)"]
    worst = 0.0
    for c, runs in times.items():
        w = [r["wall"] for r in runs]
        cpu = [r["cpu"] for r in runs]
        med = statistics.median(w)
        worst = max(worst, med)
        out.append(f"{c:>18} {fmt_s(med):>12} {fmt_s(min(w)) + '-' + fmt_s(max(w)):>18} "
                   f"{fmt_s(statistics.median(cpu)):>11}  "
                   f"{'met' if med <= HELP_TARGET_S else 'MISSED'}")
    out.append(f"target: every --help <= {HELP_TARGET_S:g} s: "
               f"{'met' if worst <= HELP_TARGET_S else 'MISSED'} (slowest median {fmt_s(worst)})")
    return out


def paper_touches() -> Path:
    path = DATA / "paper120.csv"
    if not path.exists():
        DATA.mkdir(parents=True, exist_ok=True)
        subprocess.run([str(PLANECAL), "simulate", "--robot", "puma560", "--errors", "table3",
                        "--grid", "8x12", "--random", "24", "--seed", "1", "--out", str(path),
                        "--quiet"], check=True)
    return path


def numba_cache_dirs() -> list[Path]:
    import planecal.core as core

    return [p for p in Path(core.__file__).parent.glob("__pycache__/_numba_kernel*")
            if p.suffix in (".nbi", ".nbc")]


def section_command(rounds: int) -> list[str]:
    data = paper_touches()
    argv = [str(PLANECAL), "calibrate", "--robot", "puma560", "--data", str(data), "--fix",
            "a2", "--plane-noise-mm", "0.25", "--out", str(DATA / "R120.json"), "--quiet"]
    out = ["command: planecal calibrate, the paper's 120 touches (--fix a2, NLS, guard on)"]
    # cold: no numba cache (the first run after installing); with PLANECAL_KERNEL=numba so
    # that the compile is paid (auto would not load numba at 120 touches at all)
    saved = DATA / "numba_cache"
    shutil.rmtree(saved, ignore_errors=True)
    saved.mkdir(parents=True)
    files = numba_cache_dirs()
    for f in files:
        shutil.move(str(f), saved / f.name)
    try:
        cold_numba = run_process(argv, {"PLANECAL_KERNEL": "numba"})
    finally:
        for f in saved.iterdir():
            target = next((g for g in files if g.name == f.name), None)
            if target is not None:
                shutil.move(str(f), target)
    cold_auto = run_process(argv)  # auto: 120 touches stay on numpy
    warm: dict[str, list[dict]] = {"auto": [], "numpy": [], "numba": []}
    for _ in range(rounds):
        for k in warm:
            warm[k].append(run_process(argv, {"PLANECAL_KERNEL": k}))
    out.append(f"  cold, numba kernel, no numba cache (first run after install, compile "
               f"included): wall {fmt_s(cold_numba['wall'])}, cpu {fmt_s(cold_numba['cpu'])} "
               f"(load {cold_numba['load']})")
    out.append(f"  cold, auto kernel (first run of a fresh process; 120 touches run on numpy): "
               f"wall {fmt_s(cold_auto['wall'])}, cpu {fmt_s(cold_auto['cpu'])}, "
               f"peak RSS {cold_auto['rss_mb']:.0f} MB (load {cold_auto['load']})")
    for k, runs in warm.items():
        w = [r["wall"] for r in runs]
        c = [r["cpu"] for r in runs]
        out.append(f"  warm, PLANECAL_KERNEL={k}: wall median {fmt_s(statistics.median(w))} "
                   f"(range {fmt_s(min(w))}-{fmt_s(max(w))}), cpu median "
                   f"{fmt_s(statistics.median(c))}, peak RSS "
                   f"{statistics.median(r['rss_mb'] for r in runs):.0f} MB; loads "
                   + ", ".join(r["load"].split()[0] for r in runs))
    med = statistics.median(r["wall"] for r in warm["auto"])
    out.append(f"target: warm 120-touch calibrate <= {WARM_TARGET_S:g} s (wall, auto): "
               f"{'met' if med <= WARM_TARGET_S else 'MISSED'} ({fmt_s(med)})")
    nb = statistics.median(r["wall"] for r in warm["numba"])
    out.append(f"target: numba never slower (auto vs numpy at 120 touches): auto "
               f"{fmt_s(med)}, numpy {fmt_s(statistics.median(r['wall'] for r in warm['numpy']))}"
               f", forced numba {fmt_s(nb)}")
    return out


# ---------------------------------------------------------------------------------------
# the scale table
# ---------------------------------------------------------------------------------------
def _base_touches(kind: str):
    import numpy as np

    from planecal.core.problem import Touches
    from planecal.data.io import load_model, load_robot

    if kind == "puma":
        from planecal.data.simulate import TouchPlan, simulate, true_robot

        true = true_robot(load_model("puma560"), "table3")
        sim = simulate(true, TouchPlan(grid=(0, 0), random=2000), np.random.default_rng(11))
        return Touches(theta=sim.theta_read)
    from planecal.data.describesim import ErrorStd, perturb, robot_side, simulate_description
    from planecal.data.planespec import parse_plane_option

    nominal = load_robot("ur5")
    rng = np.random.default_rng(12)
    true = perturb(nominal, ErrorStd(), rng)
    planes = [parse_plane_option("table: z = 100"),
              parse_plane_option("wall: point 500,0,300 normal -1,0,0")]
    sides = tuple(robot_side(nominal, p, 45.0, rng) for p in planes)
    sim = simulate_description(true, sides, rng, random=1000, plane_noise_mm=(0.25,) * 3,
                               joint_noise_rad=1e-4)
    return Touches(theta=sim.theta_read, plane=sim.plane)


def touch_file(kind: str, count: int) -> Path:
    """``benchmarks/data/scale/<kind>_<count>.csv`` (made once; see the module docstring)."""
    import numpy as np

    from planecal.core.problem import Touches
    from planecal.data.io import write_touches

    path = DATA / f"{kind}_{count}.csv"
    if path.exists():
        return path
    DATA.mkdir(parents=True, exist_ok=True)
    base = _base_touches(kind)
    rng = np.random.default_rng(count)
    reps = -(-count // base.count)
    theta = np.vstack([base.theta + rng.normal(0, 2e-5, base.theta.shape)
                       for _ in range(reps)])[:count]
    plane = None if base.plane is None else (base.plane * reps)[:count]
    write_touches(path, Touches(theta=theta, plane=plane),
                  comments=(f"benchmarks/scale.py: {kind}, {base.count} simulated touches "
                            f"tiled to {count}, readings jittered by N(0, 2e-5 rad)",))
    return path


METHODS = {
    "default": ("ur5", "ur5", []),
    "nls": ("puma", "puma560", ["--fix", "a2", "--plane-noise-mm", "0.25"]),
    "ilm": ("puma", "puma560", ["--fix", "a2", "--method", "ilm", "--plane-noise-mm", "0.25",
                                "--joint-noise-mrad", "0.1", "--prior-std", "inf"]),
}


def section_scale(sizes: list[int], methods: list[str]) -> list[str]:
    import json

    rows = []
    out = [f"scale: planecal calibrate at {', '.join(f'{s:g}' for s in sizes)} touches; "
           "default = map on the UR5 description (2 planes), nls/ilm = PUMA 560 model, a2 "
           "fixed; guard on"]
    for size in sizes:
        for meth in methods:
            kind, robot, extra = METHODS[meth]
            data = touch_file(kind, size)
            res = DATA / f"R_{meth}_{size}.json"
            res.unlink(missing_ok=True)
            r = run_process([str(PLANECAL), "calibrate", "--robot", robot, "--data", str(data),
                             "--out", str(res), "--quiet", *extra], LIMITS)
            size_b = res.stat().st_size if res.exists() else 0
            rms = guard = ""
            if res.exists():
                doc = json.loads(res.read_text())
                rms = f"{doc['rms_after_mm']:.4f}"
                guard = (doc.get("guard") or {}).get("action", "")
            err = "" if r["rc"] == 0 else " ".join(r["stderr"].split())[-160:]
            rows.append((size, meth, r, size_b, rms, guard, err))
            out.append(f"  {meth:>7} {size:>9,}: wall {fmt_s(r['wall']):>8}, cpu "
                       f"{fmt_s(r['cpu']):>8}, peak RSS {r['rss_mb']:6.0f} MB, RESULT.json "
                       f"{size_b / 1e6:7.2f} MB, rms {rms or '-'} mm, guard {guard or '-'}, "
                       f"exit {r['rc']}; load {r['load']}" + (f"; {err}" if err else ""))
    out.append(f"{'touches':>9} {'method':>8} {'wall':>9} {'cpu':>9} {'cpu/touch':>10} "
               f"{'peak RSS':>9} {'RSS/touch':>10} {'RESULT.json':>12} {'load (1 min)':>12}")
    for size, meth, r, size_b, _, _, _ in rows:
        out.append(f"{size:>9,} {meth:>8} {fmt_s(r['wall']):>9} {fmt_s(r['cpu']):>9} "
                   f"{r['cpu'] / size * 1e6:8.1f}us {r['rss_mb']:7.0f}MB "
                   f"{r['rss_mb'] * 1024 / size:8.2f}KB {size_b / 1e6:10.2f}MB "
                   f"{r['load'].split()[0]:>12}")
    for size, meth, r, _, _, _, _ in rows:
        if size != 10**6 or meth not in SCALE_TARGETS:
            continue
        t, mb = SCALE_TARGETS[meth]
        ok = r["rc"] == 0 and r["wall"] <= t and (mb is None or r["rss_mb"] <= mb)
        out.append(f"target: {meth} at 1e6 touches < {t:g} s" + (f" and < {mb:g} MB" if mb
                   else "") + f": {'met' if ok else 'MISSED'} (wall {fmt_s(r['wall'])}, "
                   f"peak RSS {r['rss_mb']:.0f} MB, load {r['load']})")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sections", nargs="*", help="help, command, scale (default: all)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--sizes", default="1e3,1e4,1e5,1e6")
    ap.add_argument("--methods", default="default,nls,ilm")
    args = ap.parse_args(argv)
    sections = args.sections or ["help", "command", "scale"]
    bad = sorted(set(sections) - {"help", "command", "scale"})
    if bad:
        ap.error(f"unknown section(s) {bad}: help, command, scale")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"Python {platform.python_version()}; {time.strftime('%Y-%m-%d %H:%M:%S')}; "
          f"load average at start {loadavg()}", flush=True)
    for s in sections:
        if s == "help":
            lines = section_help(args.rounds)
        elif s == "command":
            lines = section_command(args.rounds)
        else:
            sizes = [int(float(v)) for v in args.sizes.split(",")]
            lines = section_scale(sizes, args.methods.split(","))
        print("\n".join(lines), flush=True)
    print(f"load average at end {loadavg()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
