"""The paper's Figure 1: a two-link planar arm touching a line, calibrated two ways.

The arm is a ``Model`` of the project (so the kinematics and the engine are the usual ones):
row 0 = Tz(d0) Rx(90 deg) puts joint axes 1 and 2 parallel to the constraint plane p_z = 0
of frame -1, so the arm moves in the x-z plane of frame -1 and the plane cuts it in the
line z = 0 (the x axis of frame -1). Rows 1, 2 = Rz(theta_j + gamma_j) Tx(l_j). In frame 0
(on axis 1) the line is y_0 = -d0, parallel to x_0 (the paper's base frame definition).

- Paper's method: ``identify`` (NLS) with free d0, gamma1, gamma2, l2 (l1 fixed for scale;
  alpha0, alpha1, beta1, d2 fixed: the example is 2-D).
- Plane (line) equation: base on axis 1, a x + b y = 1, free a, b, gamma2, l2 (gamma1 is not
  identifiable and stays nominal, l1 fixed).

40 targets uniform on the line, Gaussian noise on both in-plane coordinates, joint readings
from the closed-form IK of the true arm (exact readings: the noise is in the points).
Lengths mm, angles rad (``LineSetup`` takes degrees where it says so).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import Model
from planecal.core.problem import PlaneProblem
from planecal.data.io import atomic_open
from planecal.identification.identify import Calibration, identify
from planecal.studies.baselines import (
    BaselineFit,
    Plane,
    PlaneEquationProblem,
    fit_plane_equation,
    frame0_pose,
    model_plane,
    to_encoder_frame,
)

FloatArray = npt.NDArray[np.float64]

FIXED_2D = ("a1", "alpha0", "alpha1", "beta1", "d2")
"""Held parameters of the 2-D example: scale l1 = a1, and the out-of-plane parameters."""


def two_link(l1: float, l2: float, d0: float, gamma1: float = 0.0, gamma2: float = 0.0,
             name: str = "two-link planar arm") -> Model:
    """The 2-link arm with the line at distance ``d0`` from axis 1 (mm, rad)."""
    params = np.array([[0.0, d0, 0.0, np.pi / 2, 0.0],
                       [gamma1, 0.0, l1, 0.0, 0.0],
                       [gamma2, 0.0, l2, 0.0, 0.0]])
    return Model(name=name, params=params, conventions=("dh", "hayati", "dh"))


def two_link_ik(model: Model, points: FloatArray, elbow: int = 1) -> FloatArray:
    """(m, 2) joint readings putting the tip at (m, 3) points of frame -1 (on the x-z plane).

    Closed form in frame 0: q2 = elbow * acos((r^2 - l1^2 - l2^2) / (2 l1 l2)),
    q1 = atan2(y, x) - atan2(l2 sin q2, l1 + l2 cos q2); readings theta = q - gamma.
    """
    rot, org = frame0_pose(model)
    p0 = (np.asarray(points, dtype=float) - org) @ rot
    l1, l2 = model.params[1, 2], model.params[2, 2]
    c2 = (p0[:, 0] ** 2 + p0[:, 1] ** 2 - l1**2 - l2**2) / (2 * l1 * l2)
    q2 = elbow * np.arccos(np.clip(c2, -1.0, 1.0))
    q1 = np.arctan2(p0[:, 1], p0[:, 0]) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return np.column_stack([q1, q2]) - model.params[1:, 0]


@dataclass(frozen=True)
class LineSetup:
    """The 2-D experiment (mm; angles in deg).

    nominal : (l1, l2, d0); errors_deg : true - nominal of (gamma1, gamma2);
    errors_mm : true - nominal of (l2, d0) (l1 is the fixed scale and stays exact);
    span : targets uniform on x in [-span, span] of frame -1; points : 40 (the paper);
    noise_mm : std of the Gaussian noise on each in-plane coordinate of the points.
    """

    nominal: tuple[float, float, float] = (500.0, 400.0, 600.0)
    errors_deg: tuple[float, float] = (1.0, -0.5)
    errors_mm: tuple[float, float] = (1.0, 2.0)
    span: float = 400.0
    points: int = 40
    noise_mm: float = 0.1

    def models(self) -> tuple[Model, Model]:
        """(nominal, true) arms."""
        l1, l2, d0 = self.nominal
        nom = two_link(l1, l2, d0, name="two-link (nominal)")
        g1, g2 = np.radians(self.errors_deg)
        true = two_link(l1, l2 + self.errors_mm[0], d0 + self.errors_mm[1], g1, g2,
                        name="two-link (true)")
        return nom, true


@dataclass(frozen=True)
class LineResult:
    """Figure 1 numbers (mm, rad). Deviations are signed distances in frame 0.

    along : (m,) position of each target along the line, mm.
    baseline_from_real, baseline_from_own : calibrated tips of the line-equation fit against
        the real line and against its own calibrated line.
    paper_from_real, paper_from_own : the same for the paper's method.
    baseline_line_error, paper_line_error : (angle rad, offset mm) of the calibrated line
        against the real line in the true robot's frame 0.
    extra : {'rms': RMS of the four deviations, 'line_error_encoder_frame': the line errors
        in the frame of the joint-1 zero (x along x_1 at reading 0), per method}.
    """

    setup: LineSetup
    true: Model
    along: FloatArray
    theta: FloatArray
    baseline: BaselineFit
    paper: Calibration
    baseline_from_real: FloatArray
    baseline_from_own: FloatArray
    paper_from_real: FloatArray
    paper_from_own: FloatArray
    baseline_line_error: tuple[float, float]
    paper_line_error: tuple[float, float]
    extra: dict = field(default_factory=dict)


def _rms(x: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def line_example(setup: LineSetup, rng: np.random.Generator) -> LineResult:
    """Simulate the 40 touches, calibrate with both approaches, return the deviations."""
    nom, true = setup.models()
    m = setup.points
    x = rng.uniform(-setup.span, setup.span, m)
    targets = np.column_stack([x, np.zeros(m), np.zeros(m)])
    noisy = targets + setup.noise_mm * np.column_stack(
        [rng.normal(size=m), np.zeros(m), rng.normal(size=m)])
    theta = two_link_ik(true, noisy)
    real0 = model_plane(true)  # the real line, true frame 0
    base = fit_plane_equation(PlaneEquationProblem(model=nom, theta=theta, fixed=FIXED_2D,
                                                   coefficients=("a", "b")))
    tips_b = tip_position(base.model.params, theta)
    paper = identify(PlaneProblem(model=nom, theta=theta, fixed=FIXED_2D,
                                  plane_sigma=setup.noise_mm))
    rot, org = frame0_pose(paper.model)
    tips_p = (tip_position(paper.model.params, theta) - org) @ rot  # calibrated, frame 0
    own_p: Plane = model_plane(paper.model)
    real_enc = to_encoder_frame(real0, true.value("gamma1"))
    enc = {"baseline": to_encoder_frame(base.plane, nom.value("gamma1")).pose_error(real_enc),
           "paper": to_encoder_frame(own_p, paper.model.value("gamma1")).pose_error(real_enc)}
    return LineResult(
        setup=setup, true=true, along=x, theta=theta, baseline=base, paper=paper,
        baseline_from_real=real0.distance(tips_b), baseline_from_own=base.distances,
        paper_from_real=real0.distance(tips_p), paper_from_own=own_p.distance(tips_p),
        baseline_line_error=base.plane.pose_error(real0),
        paper_line_error=own_p.pose_error(real0),
        extra={"rms": {"baseline_from_real": _rms(real0.distance(tips_b)),
                       "baseline_from_own": _rms(base.distances),
                       "paper_from_real": _rms(real0.distance(tips_p)),
                       "paper_from_own": _rms(own_p.distance(tips_p))},
               "line_error_encoder_frame": enc})


def plot_line_example(result: LineResult, path: str | os.PathLike) -> None:
    """Write Figure 1 (deviations from the real and the calibrated lines) as a PNG."""
    # heavy: matplotlib loads only when a figure is drawn (keeps planecal --help fast)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy, and only after matplotlib.use("Agg")

    order = np.argsort(result.along)
    s = result.along[order]
    fig, axes = plt.subplots(2, 1, figsize=(7.0, 6.6), sharex=True, layout="constrained")
    panels = ((axes[0], "line equation, base on axis 1", result.baseline_from_real,
               result.baseline_from_own, result.baseline_line_error),
              (axes[1], "paper's method, base frame on the line", result.paper_from_real,
               result.paper_from_own, result.paper_line_error))
    for ax, title, real, own, (ang, off) in panels:
        ax.plot(s, real[order], "o-", ms=3, label="deviation from the real line")
        ax.plot(s, own[order], "s--", ms=3, label="deviation from the calibrated line")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_title(f"{title}: line off by {np.degrees(ang):.3f} deg, {off:+.3f} mm",
                     fontsize=9)
        ax.set_ylabel("deviation (mm)")
    axes[1].set_xlabel("position along the line (mm)")
    fig.suptitle(f"Two-link arm, {result.setup.points} touches, noise "
                 f"{result.setup.noise_mm:g} mm", fontsize=10)
    # one legend for both panels, below them: never over the data
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=8, frameon=False)
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, format="png", dpi=120)
    plt.close(fig)
