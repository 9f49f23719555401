"""The paper's simulated experiment (sections 4-5) as a library function, and its Monte Carlo.

``run_experiment`` simulates one data set (true robot = Table 1 + Table 3, 8 x 12 grid + 24
random touches, sigma_plane = 0.25 mm, sigma_theta = 0.1 mrad), calibrates on 100 touches
with ``a2`` fixed, tests on the other 20, with NLS and with ILM. ``montecarlo`` repeats the
noise draw at fixed poses and compares reported and empirical uncertainty.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain
from planecal.core.model import Model
from planecal.core.problem import PlaneProblem, is_length
from planecal.data.ik import numerical_ik
from planecal.data.simulate import Simulation, TouchPlan, simulate, true_robot
from planecal.design.parallel import map_tasks
from planecal.identification.identify import (
    DEFAULT_PRIOR_STD,
    Calibration,
    identify,
    normal_quantile,
)

FloatArray = npt.NDArray[np.float64]

ILM_STARTS = ("honest", "nominal", "nls")

# The paper's published figures (seed sections 5.2-5.3 and Table 2, a2 fixed)
PAPER = {
    "rms_calibration_mm": 0.2515,
    "rms_test_mm": 0.2774,
    "condition_number": 74.89,
    "noise_amplification_index": 4.24e-4,
    "nls_chi2": 120.3, "nls_chi2_expected": 97,
    "ilm_chi2": 134.7, "ilm_chi2_expected": 120,
}

# seed Table 4: std of the parameter errors (mrad for angles, mm for lengths): (NLS, ILM)
TABLE4 = {
    "gamma1": (0.0907, 0.0904), "gamma2": (0.2034, 0.1985), "gamma3": (0.6604, 0.6205),
    "gamma4": (0.6621, 0.5897), "gamma5": (3.4756, 1.7146), "gamma6": (7.8142, 1.9379),
    "alpha0": (0.2131, 0.2088), "alpha1": (0.3389, 0.3352), "alpha2": (0.1758, 0.1756),
    "alpha3": (0.7979, 0.7321), "alpha4": (1.7140, 1.2930), "alpha5": (3.7753, 1.7514),
    "beta2": (4.2423, 4.1051), "a1": (0.0558, 0.0561), "a3": (0.2975, 0.2795),
    "a4": (0.0557, 0.0520), "a5": (0.6141, 0.3143), "a6": (0.0818, 0.0774),
    "d0": (0.5389, 0.5042), "d3": (3.2211, 3.0269), "d4": (3.3906, 3.1569),
    "d5": (6.4105, 3.2808), "d6": (4.2362, 4.0878),
}


@dataclass(frozen=True)
class ExperimentSetup:
    """One simulated calibration experiment.

    Attributes
    ----------
    nominal : Model
    true : Model
        The simulated real robot.
    plan : TouchPlan
        Where and how the probe touches; noise sigmas of the simulation.
    n_test : int
        Touches held out for testing (the paper: 20 of 120).
    fixed : tuple of str
        Held at their nominal value (the paper: ``a2``).
    assumed_plane_sigma, assumed_joint_sigma : float
        The sigmas the calibration assumes (mm, rad); default: the simulated ones.
    ilm_start : {'honest', 'nominal', 'nls'}
        ILM prior mean: ``'honest'`` draws it from the prior around the truth (what the paper
        did: "initial estimates were modified to match the a priori std"), ``'nominal'`` uses
        the nominal model (with Table 3 errors this breaks the 2 mrad prior on purpose),
        ``'nls'`` the NLS estimate.
    prior_std : (length mm, angle rad)
    methods : tuple of str
    """

    nominal: Model
    true: Model
    plan: TouchPlan = field(default_factory=TouchPlan)
    n_test: int = 20
    fixed: tuple[str, ...] = ("a2",)
    assumed_plane_sigma: float | None = None
    assumed_joint_sigma: float | None = None
    ilm_start: str = "honest"
    prior_std: tuple[float, float] = DEFAULT_PRIOR_STD
    methods: tuple[str, ...] = ("nls", "ilm")

    @property
    def plane_sigma(self) -> float:
        if self.assumed_plane_sigma is not None:
            return self.assumed_plane_sigma
        return float(self.plan.plane_noise_mm[2])

    @property
    def joint_sigma(self) -> float:
        if self.assumed_joint_sigma is not None:
            return self.assumed_joint_sigma
        return float(np.max(np.atleast_1d(self.plan.joint_noise_rad)))


@dataclass(frozen=True)
class Experiment:
    """One run: the simulated data, the split and each method's calibration."""

    setup: ExperimentSetup
    simulation: Simulation
    calibration_index: npt.NDArray[np.intp]
    test_index: npt.NDArray[np.intp]
    results: dict[str, Calibration]
    start: Model | None  # the ILM prior mean used


def split(m: int, n_test: int,
          rng: np.random.Generator) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Random calibration/test split of m touches."""
    perm = rng.permutation(m)
    return np.sort(perm[n_test:]), np.sort(perm[:n_test])


def _prior_dict(free: tuple[str, ...], prior_std: tuple[float, float]) -> dict[str, float]:
    return {nm: (prior_std[0] if is_length(nm) else prior_std[1]) for nm in free}


def calibrate_simulation(setup: ExperimentSetup, sim: Simulation, cal_idx, test_idx,
                         rng: np.random.Generator) -> tuple[dict[str, Calibration], Model | None]:
    """Calibrate one simulated data set with every method of ``setup``."""
    theta = sim.theta_read
    base = PlaneProblem(model=setup.nominal, theta=theta[cal_idx], fixed=setup.fixed,
                        plane_sigma=setup.plane_sigma,
                        test_theta=theta[test_idx] if len(test_idx) else None)
    results: dict[str, Calibration] = {}
    start = None
    if "nls" in setup.methods:
        results["nls"] = identify(base, method="nls")
    if "ilm" in setup.methods:
        free = base.free
        prior = _prior_dict(free, setup.prior_std)
        if setup.ilm_start == "honest":
            idx = [setup.true.index(nm) for nm in free]
            vec = setup.true.vector.copy()
            vec[idx] += rng.normal(size=len(idx)) * np.array([prior[nm] for nm in free])
            start = setup.true.with_vector(vec, name=f"{setup.nominal.name} (prior mean)")
            # the fixed scale length stays at its nominal value, as in the NLS
            start = start.with_values({nm: setup.nominal.value(nm) for nm in setup.fixed})
        elif setup.ilm_start == "nls":
            start = results["nls"].model if "nls" in results else identify(base).model
        else:
            start = setup.nominal
        ilm = replace(base, model=start, joint_sigma=np.full(theta.shape[1], setup.joint_sigma),
                      prior_std=prior)
        cal = identify(ilm, method="ilm")
        results["ilm"] = cal
    return results, start


def run_experiment(setup: ExperimentSetup, rng: np.random.Generator) -> Experiment:
    """Simulate the data set of ``setup`` and calibrate it."""
    sim = simulate(setup.true, setup.plan, rng, nominal=setup.nominal)
    cal_idx, test_idx = split(sim.theta_read.shape[0], setup.n_test, rng)
    results, start = calibrate_simulation(setup, sim, cal_idx, test_idx, rng)
    return Experiment(setup=setup, simulation=sim, calibration_index=cal_idx,
                      test_index=test_idx, results=results, start=start)


def paper_setup(nominal: Model, **changes) -> ExperimentSetup:
    """The paper's experiment on ``nominal`` (true robot = nominal + Table 3)."""
    return ExperimentSetup(nominal=nominal, true=true_robot(nominal, "table3"), **changes)


# -----------------------------------------------------------------------------------------
# Monte Carlo
# -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MonteCarloRow:
    """Per-parameter statistics over the trials (mm and rad)."""

    name: str
    bias: float
    empirical_std: float
    mean_reported_std: float
    coverage95: float


@dataclass(frozen=True)
class MonteCarloSummary:
    method: str
    trials: int
    rows: tuple[MonteCarloRow, ...]
    chi2: FloatArray  # (trials,)
    chi2_expected: float
    rms_after: FloatArray
    converged: int

    @property
    def chi2_mean(self) -> float:
        return float(np.mean(self.chi2))

    def chi2_ks_pvalue(self) -> float:
        """Kolmogorov-Smirnov p-value of the chi-square sample against chi2(expected)."""
        from scipy import stats  # deferred: scipy.stats takes ~0.6 s to import

        return float(stats.kstest(self.chi2, "chi2", args=(self.chi2_expected,)).pvalue)


@dataclass(frozen=True)
class MonteCarlo:
    setup: ExperimentSetup
    summaries: dict[str, MonteCarloSummary]


def _noise_trial(setup: ExperimentSetup, base: Simulation, cal_idx, test_idx,
                 seed: int) -> dict[str, tuple]:
    """One trial: new noise at the fixed poses of ``base``, calibrate, return estimates."""
    rng = np.random.default_rng(seed)
    plan = setup.plan
    m, n = base.theta_true.shape
    tip = base.target + rng.normal(size=(m, 3)) * np.asarray(plan.plane_noise_mm)
    rot = chain(setup.true.params, base.theta_true).tip_rotation
    theta_true, ok = numerical_ik(setup.true, tip, rot, base.theta_true)
    joint_sigma = np.broadcast_to(np.asarray(plan.joint_noise_rad, dtype=float), (n,))
    theta_read = theta_true + rng.normal(size=(m, n)) * joint_sigma
    sim = replace(base, theta_true=theta_true, theta_read=theta_read, tip_true=tip)
    results, _ = calibrate_simulation(setup, sim, cal_idx, test_idx, rng)
    out = {}
    for meth, cal in results.items():
        err = np.array([cal.values[nm] - setup.true.value(nm) for nm in cal.free])
        std = np.array([cal.std[nm] for nm in cal.free])
        out[meth] = (err, std, cal.chi2, cal.chi2_expected, cal.rms_after, cal.converged,
                     cal.free, bool(np.all(ok)))
    return out


def _trial_star(args):
    return _noise_trial(*args)


def montecarlo(setup: ExperimentSetup, trials: int, rng: np.random.Generator, *,
               jobs: int = 1, scheduler: str | None = None,
               progress: Callable[[int], object] | None = None) -> MonteCarlo:
    """Repeat the noise draw ``trials`` times at fixed poses and compare the statistics.

    The poses (targets, tilts, wrist angles) and the calibration/test split are drawn once
    from ``rng``; every trial draws new endpoint and joint noise from its own seed, so the
    result does not depend on ``jobs`` or ``scheduler`` (``design.parallel.map_tasks``: a
    dask.distributed scheduler address, else ``jobs`` local processes). ``progress(k)`` is
    called after each finished trial.
    """
    base = simulate(setup.true, setup.plan, rng, nominal=setup.nominal)
    cal_idx, test_idx = split(base.theta_read.shape[0], setup.n_test, rng)
    seeds = rng.integers(0, 2**63 - 1, size=trials)
    args = [(setup, base, cal_idx, test_idx, int(s)) for s in seeds]
    outs: list[dict] = map_tasks(_trial_star, args, jobs=jobs, scheduler=scheduler,
                                 progress=progress)
    summaries = {}
    for meth in setup.methods:
        errs = np.array([o[meth][0] for o in outs])
        stds = np.array([o[meth][1] for o in outs])
        free = outs[0][meth][6]
        z = normal_quantile(0.975)
        cover = np.mean(np.abs(errs) <= z * stds, axis=0)
        rows = tuple(
            MonteCarloRow(name=nm, bias=float(np.mean(errs[:, k])),
                          empirical_std=float(np.std(errs[:, k], ddof=1)),
                          mean_reported_std=float(np.mean(stds[:, k])),
                          coverage95=float(cover[k]))
            for k, nm in enumerate(free)
        )
        summaries[meth] = MonteCarloSummary(
            method=meth, trials=trials, rows=rows,
            chi2=np.array([o[meth][2] for o in outs], dtype=float),
            chi2_expected=float(outs[0][meth][3]),
            rms_after=np.array([o[meth][4] for o in outs]),
            converged=int(sum(o[meth][5] for o in outs)),
        )
    return MonteCarlo(setup=setup, summaries=summaries)


def ilm_problem(exp: Experiment, start: Model | None = None) -> PlaneProblem:
    """The ILM problem of ``exp``'s calibration touches, started at ``start``.

    As the experiment's ILM (noise, fixed names and prior of its calibration), without the
    test touches; ``start`` (the prior mean) defaults to the nominal model: e.g. to show
    what a false prior does.
    """
    s = exp.setup
    theta = exp.simulation.theta_read
    return PlaneProblem(model=s.nominal if start is None else start,
                        theta=theta[exp.calibration_index], fixed=s.fixed,
                        plane_sigma=s.plane_sigma,
                        joint_sigma=np.full(theta.shape[1], s.joint_sigma),
                        prior_std=exp.results["ilm"].settings["prior_std"])


def largest_error(cal: Calibration, true: Model) -> tuple[str, float]:
    """The free parameter with the largest |calibrated - true| / std, and that ratio."""
    z = {nm: abs(cal.values[nm] - true.value(nm)) / cal.std[nm] for nm in cal.free}
    nm = max(z, key=z.__getitem__)
    return nm, z[nm]
