"""planecal benchmarks: in-process timings with warm-up, median and spread over rounds.

    python benchmarks/run.py                 # every case
    python benchmarks/run.py fk nls          # cases whose name contains 'fk' or 'nls'
    python benchmarks/run.py --rounds 5 --repeat 4
    python benchmarks/run.py fk --kernel both    # each case on the numpy and the numba kernel

``--kernel`` (numpy, numba or both; default both when numba is installed, else numpy) runs
every selected case on each kernel (``kinematics.use_kernel``); the table has a kernel
column, and the numba kernel's compile or cache-load time (not a timed cost) is printed once.
Each case runs once to warm up; then ``rounds`` rounds, each timing every selected case
``repeat`` times in turn (cases interleaved, so a burst of load hits all of them). The table
gives the median over all timings, the interquartile range, the range of the per-round
medians and the target where an issue sets one; the load average is read before each round.
Timings are wall-clock (time.perf_counter). After the table: the FLOP and memory-bandwidth
floors of FK + Jacobian and of the 1000-pose plane fit (``floors``).
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared 2-core machine OpenBLAS threads spin against other
# processes and make a (1000 x 23) lstsq 15-60x slower (see benchmarks/README.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import importlib.util
import platform
import sys
import time
from collections.abc import Callable

import numpy as np

from planecal.core.kinematics import tip_jacobian, tip_position, use_kernel
from planecal.core.problem import PlaneProblem
from planecal.data.io import load_model
from planecal.data.simulate import TouchPlan, candidate_poses, simulate
from planecal.errors import PlanecalError
from planecal.identification.identify import identify
from planecal.studies.experiment import paper_setup, split

CASES: dict[str, tuple[Callable[[], Callable[[], object]], float | None, int]] = {}


def case(name: str, target_s: float | None = None, repeat: int | None = None):
    """Register a benchmark: ``setup()`` returns the zero-argument callable to time."""

    def deco(setup):
        CASES[name] = (setup, target_s, repeat or 0)
        return setup

    return deco


def _theta(m: int) -> np.ndarray:
    return np.random.default_rng(0).uniform(-np.pi, np.pi, size=(m, 6))


for _m in (1_000, 10_000, 100_000):
    def _fk(m=_m):
        p, th = load_model("puma560").params, _theta(m)
        return lambda: tip_position(p, th)

    def _fkj(m=_m):
        p, th = load_model("puma560").params, _theta(m)
        return lambda: tip_jacobian(p, th)

    case(f"fk {_m} poses")(_fk)
    case(f"fk+jacobian {_m} poses", 0.060 if _m == 100_000 else None)(_fkj)


def _plane_problem(poses: int, method: str) -> Callable[[], object]:
    nominal = load_model("puma560")
    setup = paper_setup(nominal)
    rng = np.random.default_rng(1)
    if poses <= 120:
        sim = simulate(setup.true, setup.plan, rng)
        idx, _ = split(sim.theta_read.shape[0], sim.theta_read.shape[0] - poses, rng)
        theta = sim.theta_read[idx]
    else:
        theta = candidate_poses(setup.true, poses, TouchPlan(), rng).theta_read
    kw = {"plane_sigma": 0.25}
    if method == "ilm":
        kw["joint_sigma"] = np.full(6, 1e-4)
    problem = PlaneProblem(model=nominal, theta=theta, fixed=("a2",), **kw)
    return lambda: identify(problem, method=method)


case("plane NLS 100 poses", 0.004)(lambda: _plane_problem(100, "nls"))
case("plane ILM 100 poses", 0.008)(lambda: _plane_problem(100, "ilm"))
case("plane NLS 1000 poses")(lambda: _plane_problem(1000, "nls"))
case("plane ILM 1000 poses")(lambda: _plane_problem(1000, "ilm"))


def _sim120():
    setup = paper_setup(load_model("puma560"))
    # a fresh generator each call: every run does the same work
    return lambda: simulate(setup.true, setup.plan, np.random.default_rng(2))


case("simulate 120 touches (IK)")(_sim120)


def _points700(method: str) -> Callable[[], object]:
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import shared_case
    from compare import planecal_problem

    from planecal.identification.points import identify_points

    problem = planecal_problem(shared_case.load_case())
    return lambda: identify_points(problem, method=method)


case("points NLS 700 (UR10 shared case)")(lambda: _points700("nls"))
case("points ILM 700 (UR10 shared case)")(lambda: _points700("ilm"))


def _pose_study():
    from planecal.design.poses import pose_study

    setup = paper_setup(load_model("puma560"))
    return lambda: pose_study(setup.nominal, setup.plan, np.random.default_rng(3))


def _select():
    from planecal.design.poses import select

    setup = paper_setup(load_model("puma560"))
    nominal = setup.nominal
    theta = candidate_poses(setup.true, 5000, TouchPlan(), np.random.default_rng(4)).theta_read
    free = [nominal.index(nm) for nm in nominal.free_names(("a2",))]
    J = tip_jacobian(nominal.params, theta).d_params[:, 2, free]
    return lambda: select(J, 120)


def _montecarlo():
    from planecal.studies.experiment import montecarlo

    setup = paper_setup(load_model("puma560"))
    return lambda: montecarlo(setup, 500, np.random.default_rng(5), jobs=2)


def _points60():
    """The paper's open-loop case: 60 points, 0.1 mm, 27 parameters (issue 5)."""
    from planecal.core.problem import PointProblem
    from planecal.data.pointsim import simulate_points, workspace_poses
    from planecal.identification.points import identify_points

    setup = paper_setup(load_model("puma560"))
    rng = np.random.default_rng(6)
    theta = workspace_poses(setup.true, 60, rng)
    sim = simulate_points(setup.true, theta, rng, noise_mm=0.1)
    problem = PointProblem(model=setup.nominal, theta=sim.theta_read, points=sim.points)
    return lambda: identify_points(problem, method="nls")


case("points NLS 60 (PUMA, 27 parameters)", 0.004)(_points60)
case("pose study (paper Fig. 3, defaults)", 10.0, repeat=1)(_pose_study)
case("pose selection 120 of 5000 (O4)", 10.0, repeat=3)(_select)
case("montecarlo --trials 500 --jobs 2", 60.0, repeat=1)(_montecarlo)


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return (f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"numpy {np.__version__}")


def loadavg() -> str:
    try:
        with open("/proc/loadavg") as fh:
            return " ".join(fh.read().split()[:3])
    except OSError:
        return "n/a"


def run(names: list[str], repeat: int, rounds: int = 5,
        kernels: tuple[str, ...] = ("numpy",)) -> tuple[list, list[str]]:
    """Rows (name, kernel, median, q1, q3, lo, hi of the round medians, target) and the load
    average before each round. Every selected case runs on every kernel in ``kernels``."""
    fns = {}
    for name, (setup, target, rep) in CASES.items():
        if names and not any(n.lower() in name.lower() for n in names):
            continue
        for kernel in kernels:
            with use_kernel(kernel):
                fn = setup()
                fn()  # warm-up
            fns[name, kernel] = (fn, target, rep or repeat)
    times: dict[tuple[str, str], list[float]] = {key: [] for key in fns}
    medians: dict[tuple[str, str], list[float]] = {key: [] for key in fns}
    loads = []
    for _ in range(rounds):
        loads.append(loadavg())
        for key, (fn, _, rep) in fns.items():
            ts = []
            with use_kernel(key[1]):
                for _ in range(rep):
                    t = time.perf_counter()
                    fn()
                    ts.append(time.perf_counter() - t)
            times[key] += ts
            medians[key].append(float(np.median(ts)))
    rows = []
    for (name, kernel), (_, target, _) in fns.items():
        q1, med, q3 = np.percentile(times[name, kernel], [25, 50, 75])
        rows.append((name, kernel, med, q1, q3, min(medians[name, kernel]),
                     max(medians[name, kernel]), target))
    return rows, loads


def load_numba() -> tuple[float, float]:
    """(seconds to import numba, seconds to compile the numba kernel or load it from numba's
    cache): the one-off cost of the numba kernel in a process, measured in this one."""
    t = time.perf_counter()
    import numba  # noqa: F401  (timed on its own: the import is part of the one-off cost)

    t_import = time.perf_counter() - t
    t = time.perf_counter()
    with use_kernel("numba"):  # the first numba call: compiles or loads the kernels
        pass
    return t_import, time.perf_counter() - t


def stream_bandwidth(nbytes: int = 84_000_000) -> tuple[float, float]:
    """(write, write-to-fresh-memory) bandwidth in bytes/s: filling a preallocated array
    and allocating + filling a new one (page faults and zeroing included), best of 5; the
    fresh one the better of one thread and, when numba is installed, every core (a
    ``prange`` fill: the kernels write their results from every core)."""
    a = np.empty(nbytes // 8)
    a.fill(1.0)
    fills: list[Callable[[np.ndarray], None]] = [lambda x: x.fill(2.0)]
    if importlib.util.find_spec("numba"):
        import numba

        @numba.njit(parallel=True)
        def parallel_fill(x):
            blocks = (x.shape[0] + 65535) // 65536
            for b in numba.prange(blocks):
                x[b * 65536:min(x.shape[0], (b + 1) * 65536)] = 2.0

        parallel_fill(np.empty(8))
        fills.append(parallel_fill)
    warm, fresh = [], []
    for _ in range(5):
        t = time.perf_counter()
        a.fill(2.0)
        warm.append(time.perf_counter() - t)
        for fill in fills:
            t = time.perf_counter()
            fill(np.empty(nbytes // 8))
            fresh.append(time.perf_counter() - t)
    return nbytes / min(warm), nbytes / min(fresh)


def numpy_flop_rate(n: int = 4096) -> float:
    """Best flop/s of one numpy ufunc on in-cache float64 arrays (one flop per element):
    the fastest rate at which numpy code like the kinematics can possibly run."""
    a, b, c = np.random.default_rng(0).random((3, n))
    best = np.inf
    for _ in range(50):
        t = time.perf_counter()
        for _ in range(20):
            np.multiply(a, b, out=c)
        best = min(best, (time.perf_counter() - t) / 20)
    return n / best


def dgemm_rate(n: int = 1024) -> float:
    """Best flop/s of a float64 (n, n) @ (n, n) product (2 n^3 flops) on one BLAS thread:
    the machine's measured peak on one core (a dgemm probe), the honest FLOP floor."""
    a, b = np.random.default_rng(0).random((2, n, n))
    a @ b
    best = np.inf
    for _ in range(7):
        t = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t)
    return 2.0 * n**3 / best


def trig_rate(m: int = 100_000, n: int = 6) -> tuple[float, str]:
    """Best (cos, sin) pairs per second of float64 angles on one thread, and by what: the
    faster of numpy's ``np.cos`` + ``np.sin`` and, when numba is installed, a compiled loop
    over libm's ``cos``/``sin`` (numba's own; llvmlite as shipped on PyPI has no vector math
    library, and numpy 2's float64 sin/cos are scalar). An FK + J of m poses needs m n pairs
    (the joint angles plus their offsets); no kernel built on these functions runs faster."""
    th = np.random.default_rng(0).uniform(-np.pi, np.pi, (m, n))
    c, s = np.empty_like(th), np.empty_like(th)

    def numpy_pairs() -> None:
        np.cos(th, out=c)
        np.sin(th, out=s)

    timed: dict[str, Callable[[], None]] = {"numpy": numpy_pairs}
    if importlib.util.find_spec("numba"):
        import numba

        @numba.njit(nogil=True)
        def libm_pairs(th, c, s):
            for i in range(th.shape[0]):
                for j in range(th.shape[1]):
                    c[i, j] = np.cos(th[i, j])
                    s[i, j] = np.sin(th[i, j])

        libm_pairs(th[:1], c[:1], s[:1])
        timed["numba (libm)"] = lambda: libm_pairs(th, c, s)
    best = {}
    for name, f in timed.items():
        ts = []
        for _ in range(7):
            t = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t)
        best[name] = th.size / min(ts)
    name = max(best, key=lambda k: best[k])
    return best[name], name


def floors(rows: list) -> list[str]:
    """FLOP and memory-bandwidth floors of FK + Jacobian (1e3, 1e5 poses) and of the
    1000-pose plane NLS, against the measured medians in ``rows`` (one line per kernel; the
    FLOP floor is numpy's, which compiled code is not bound by)."""
    med = {(r[0], r[1]): r[2] for r in rows}
    kernels = list(dict.fromkeys(r[1] for r in rows))
    bw_warm, bw_fresh = stream_bandwidth()
    ufunc = numpy_flop_rate()
    rate = dgemm_rate()
    pairs, pairs_by = trig_rate()
    cores = os.cpu_count() or 1
    n1, N = 7, 23
    # per pose and row: x', y' 18 flops, origin 12, the 3x3 rotation product 45, the two
    # differences p - o 6, three cross products 27: 108; 7 rows; sin/cos of 6 angles ~240
    fk_flops = n1 * 108 + 240
    out = [f"floors: write bandwidth {bw_warm / 1e9:.1f} GB/s to warm memory, "
           f"{bw_fresh / 1e9:.1f} GB/s to fresh memory (page faults + zeroing); FLOP floor "
           f"at {rate / 1e9:.2f} Gflop/s, the machine's peak on one core (a 1024^3 dgemm "
           f"probe, one BLAS thread; {cores} cores: {cores * rate / 1e9:.1f} Gflop/s); numpy's "
           f"best ufunc rate {ufunc / 1e9:.2f} Gflop/s (x{rate / ufunc:.0f} below it) for "
           f"reference; float64 cos + sin {pairs / 1e6:.0f} M pairs/s on one thread "
           f"({1e9 / pairs:.1f} ns a pair, by {pairs_by}: the fastest available)"]
    for m in (1000, 100_000):
        name = f"fk+jacobian {m} poses"
        for kernel in kernels:
            if (name, kernel) not in med:
                continue
            t = med[name, kernel]
            nbytes = (5 * n1 + 1) * 3 * 8 * m  # d_params + tip, written once
            f_floor = fk_flops * m / rate
            b_floor = nbytes / bw_fresh
            t_floor = (n1 - 1) * m / pairs  # cos/sin of theta_j + gamma_j, j = 1..n
            par = (f", {t / (f_floor / cores):.1f}x the {cores}-core FLOP floor (the numba "
                   "kernel runs its pose blocks on every core)" if kernel == "numba" else "")
            out.append(f"  {name}{_on(kernel, kernels)}: {fk_flops * m / 1e6:.0f} Mflop -> "
                       f"{1e3 * f_floor:.1f} ms on one core; {nbytes / 1e6:.0f} MB out -> "
                       f"{1e3 * b_floor:.1f} ms; {(n1 - 1) * m:,} cos/sin pairs -> "
                       f"{1e3 * t_floor:.1f} ms on one core, {1e3 * t_floor / cores:.1f} ms "
                       f"on {cores}; measured {1e3 * t:.1f} ms = "
                       f"{t / f_floor:.1f}x the one-core FLOP floor (target: within 3x){par}, "
                       f"{t / max(f_floor, b_floor, t_floor / cores):.1f}x the largest floor")
            if m == 100_000 and 3 * f_floor < b_floor:  # the case the target is set on
                out.append(f"    3x the FLOP floor ({1e3 * 3 * f_floor:.1f} ms) is below what "
                           f"this machine can do for a fresh result: writing it to fresh "
                           f"memory alone takes {1e3 * b_floor:.1f} ms")
    name = "plane NLS 100 poses"
    for kernel in kernels:
        if (name, kernel) not in med:
            continue
        t = med[name, kernel]
        it, m = 6, 100
        flops = it * (m * 0.6 * fk_flops + 2 * m * N * N) + 6 * m * N * N
        arith = flops / rate
        out.append(f"  {name}{_on(kernel, kernels)}: ~{flops / 1e6:.2f} Mflop -> "
                   f"{1e3 * arith:.2f} ms of arithmetic at the one-core peak; measured "
                   f"{1e3 * t:.2f} ms: {100 * arith / t:.0f} % arithmetic, "
                   f"{100 * (1 - arith / t):.0f} % overhead (interpreter, numpy dispatch, "
                   "small-array calls)")
    name = "plane NLS 1000 poses"
    for kernel in kernels:
        if (name, kernel) not in med:
            continue
        t = med[name, kernel]
        it, m = 6, 1000
        # per iteration: FK + z-row Jacobian (~60 % of the full one) + step-control FK,
        # lstsq of (m + N) x N ~ 2 m N^2; statistics at the end: SVD ~ 4 m N^2 + Gram 2 m N^2
        flops = it * (m * 0.6 * fk_flops + 2 * m * N * N) + 6 * m * N * N
        f_floor = flops / rate
        out.append(f"  {name}{_on(kernel, kernels)}: ~{flops / 1e6:.1f} Mflop ({it} "
                   f"iterations) -> {1e3 * f_floor:.1f} ms; measured {1e3 * t:.1f} ms = "
                   f"{t / f_floor:.1f}x the FLOP floor (target: within 10x)")
    return out


def _on(kernel: str, kernels: list[str]) -> str:
    """" (numba)" after a case name where several kernels ran, else nothing."""
    return f" ({kernel})" if len(kernels) > 1 else ""


def targets(rows: list) -> list[str]:
    """Per case with a target: which kernels met it."""
    out = []
    cases = dict.fromkeys((r[0], r[7]) for r in rows if r[7] is not None)
    for name, target in cases:
        met = [f"{r[1]} {1e3 * r[2]:.2f} ms" for r in rows if r[0] == name and r[2] <= target]
        missed = [f"{r[1]} {1e3 * r[2]:.2f} ms" for r in rows if r[0] == name and r[2] > target]
        out.append(f"target {name} <= {1e3 * target:.0f} ms: met by "
                   f"{', '.join(met) or 'no kernel'}"
                   + (f"; missed by {', '.join(missed)}" if missed else ""))
    return out





def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*")
    ap.add_argument("--repeat", type=int, default=4, help="timed runs per case and round")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--kernel", choices=("numpy", "numba", "both"), default=None,
                    help="FK + Jacobian kernel(s) to time every case on (default: both when "
                         "numba is installed, else numpy)")
    args = ap.parse_args(argv)
    choice = args.kernel or ("both" if importlib.util.find_spec("numba") else "numpy")
    kernels = ("numpy", "numba") if choice == "both" else (choice,)
    print(f"machine: {machine()}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M:%S')}; load average at start {loadavg()}")
    print(f"kernels: {', '.join(kernels)}")
    if "numba" in kernels:
        try:
            t_import, t_load = load_numba()
        except (ImportError, PlanecalError) as exc:
            print(f"run.py: error: {exc}", file=sys.stderr)
            return 2
        print(f"numba compile/cache load: {t_load:.2f} s (after import numba: {t_import:.2f} s; "
              "one-off per process, not timed)")
    rows, loads = run(args.cases, args.repeat, args.rounds, kernels)
    print(f"{args.rounds} rounds; load average per round: {'; '.join(loads)}; "
          f"at end {loadavg()}")
    print(f"{'case':38}{'kernel':>7}{'median':>11}{'IQR':>21}{'round medians':>21}"
          f"{'target':>9}  ok")
    for name, kernel, med, q1, q3, lo, hi, target in rows:
        ok = "" if target is None else ("yes" if med <= target else "MISSED")
        tgt = "" if target is None else f"{1e3 * target:.0f} ms"
        print(f"{name:38}{kernel:>7}{1e3 * med:>8.2f} ms{f'{1e3 * q1:.2f}-{1e3 * q3:.2f} ms':>21}"
              f"{f'{1e3 * lo:.2f}-{1e3 * hi:.2f} ms':>21}{tgt:>9}  {ok}")
    for line in targets(rows):
        print(line)
    for line in floors(rows):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
