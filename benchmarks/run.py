"""planecal benchmarks: in-process timings with warm-up, median and spread.

    python benchmarks/run.py                 # every case
    python benchmarks/run.py fk nls          # cases whose name contains 'fk' or 'nls'
    python benchmarks/run.py --repeat 50

Each case runs once to warm up, then ``repeat`` times; the table gives the median, the
interquartile range and the target where an issue sets one. Timings are wall-clock
(time.perf_counter) on whatever else the machine is doing: run it on an idle machine.
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared 2-core machine OpenBLAS threads spin against other
# processes and make a (1000 x 23) lstsq 15-60x slower (see benchmarks/README.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import platform
import sys
import time
from collections.abc import Callable

import numpy as np

from planecal.core.kinematics import tip_jacobian, tip_position
from planecal.core.problem import PlaneProblem
from planecal.data.io import load_model
from planecal.data.simulate import TouchPlan, candidate_poses, simulate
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
    case(f"fk+jacobian {_m} poses", 0.2 if _m == 100_000 else None)(_fkj)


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


case("plane NLS 100 poses", 0.010)(lambda: _plane_problem(100, "nls"))
case("plane ILM 100 poses", 0.030)(lambda: _plane_problem(100, "ilm"))
case("plane NLS 1000 poses")(lambda: _plane_problem(1000, "nls"))
case("plane ILM 1000 poses")(lambda: _plane_problem(1000, "ilm"))


def _sim120():
    setup = paper_setup(load_model("puma560"))
    rng = np.random.default_rng(2)
    return lambda: simulate(setup.true, setup.plan, rng)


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


case("points NLS 60 (PUMA, 27 parameters)", 0.010)(_points60)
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


def run(names: list[str], repeat: int) -> list[tuple[str, float, float, float, float | None]]:
    rows = []
    for name, (setup, target, rep) in CASES.items():
        if names and not any(n.lower() in name.lower() for n in names):
            continue
        fn = setup()
        if not rep or rep > 1:
            fn()  # warm-up (skipped for the single-shot studies)
        times = []
        for _ in range(rep or repeat):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        q1, med, q3 = np.percentile(times, [25, 50, 75])
        rows.append((name, med, q1, q3, target))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="*")
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args(argv)
    print(f"machine: {machine()}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M:%S')}")
    print(f"{'case':36}{'median':>12}{'IQR':>22}{'target':>10}  ok")
    for name, med, q1, q3, target in run(args.cases, args.repeat):
        ok = "" if target is None else ("yes" if med <= target else "MISSED")
        tgt = "" if target is None else f"{1e3 * target:.0f} ms"
        print(f"{name:36}{1e3 * med:>9.2f} ms{f'{1e3 * q1:.2f}-{1e3 * q3:.2f} ms':>22}"
              f"{tgt:>10}  {ok}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
