"""From what a user has to an identification problem: robot, touches, planes.

A user has a model in identification form (``Model``, e.g. the built-in ``puma560``) or a
robot description in its own base frame (standard/modified DH or URDF,
``planecal.robot.describe``), and touches labelled by plane. ``assemble`` builds the one
``PlaneProblem`` that ``identify`` solves:

1. For a description, the reference plane (the first plane in the file, or
   ``reference``) is fitted (SVD) to the nominal-model tip points of its touches, and
   ``convert.to_identification`` puts frame -1 on it (paper section 3.1).
2. Every other plane becomes a ``PlaneSpec`` (3 parameters), started from the SVD fit of its
   nominal tip points in frame -1.
3. A joint that never moves in the data (spread below ``frozen_deg``) cannot separate its
   own row from its neighbours: its offset and row parameters are held at nominal and
   reported, not fitted.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import tip_position
from planecal.core.model import KINDS, Model, parse_name
from planecal.core.planes import PlaneSpec, fit_plane_points
from planecal.core.problem import PlaneProblem, Touches, every_kth
from planecal.errors import InputError
from planecal.identification.identify import identifiability_of
from planecal.robot.convert import to_identification
from planecal.robot.describe import description_fk

if TYPE_CHECKING:  # annotations only: the robot package is imported where it is used
    from planecal.robot.convert import Conversion
    from planecal.robot.describe import RobotDescription

FloatArray = npt.NDArray[np.float64]
FROZEN_DEG = 0.05
"""A joint whose readings span less than this (deg) over all touches never moved."""
PARALLEL_PLANES_DEG = 1.0
"""Planes whose fitted normals are within this (deg) of the reference are reported as
nearly parallel (a hint for ``--parallel``)."""


@dataclass(frozen=True)
class Assembled:
    """An identification problem and how it was built.

    Attributes
    ----------
    problem : PlaneProblem
    labels : tuple of str
        Plane labels, reference first (index = ``plane_of`` value).
    conversion : planecal.robot.convert.Conversion or None
        The description -> identification conversion (None for a Model input).
    frozen_joints : tuple of int
        Joints (1-based) that never moved; their rows are held.
    held : tuple of str
        Parameters held because of frozen joints.
    notes : tuple of str
        One line per decision, for the summary.
    plane_fits : dict label -> (normal (3,), offset mm, rms mm) of the nominal tip points
    tips : (m, 3) the nominal tip points of ``problem.model`` (frame -1), mm, which the plane
        fits were made of (the pipeline's nominal checks use them too)
    """

    problem: PlaneProblem
    labels: tuple[str, ...]
    conversion: Conversion | None
    frozen_joints: tuple[int, ...]
    held: tuple[str, ...]
    notes: tuple[str, ...]
    plane_fits: dict
    tips: FloatArray | None = field(default=None, repr=False, compare=False)

    @property
    def held_reasons(self) -> dict[str, str]:
        """Parameter -> why it is held, for the parameters held for frozen joints."""
        return {nm: f"joint {_row_of(nm)} never moves in these touches, so this cannot be "
                    "separated from its neighbours' parameters" for nm in self.held}


SEPARATION_TOLERANCE_MM = 10.0
SEPARATION_TOLERANCE_FRACTION = 0.2
"""A known plane separation must agree with the nominal model's own estimate within
max(10 mm, 20%): the nominal robot is accurate to millimetres, so a larger disagreement is a
wrong sign, plane or unit, and fixing the scale to it would stretch or mirror the robot."""


def _check_separation(label: str, reference: str, given: float, nominal: float) -> None:
    """Refuse a known separation that contradicts the nominal model (sign or size)."""
    limit = max(SEPARATION_TOLERANCE_MM, SEPARATION_TOLERANCE_FRACTION * abs(nominal))
    if abs(given - nominal) <= limit:
        return
    flipped = abs(-given - nominal) <= limit
    raise InputError(
        f"the separation given for plane '{label}' ({given:g} mm) contradicts the nominal "
        f"model, which puts it at {nominal:+.1f} mm from the reference plane '{reference}' "
        "(measured along the reference plane's normal, positive towards the robot, i.e. a "
        "plane nearer the robot is positive)"
        + (f"; the sign is wrong: give {label}={-given:g}" if flipped else
           f"; check the plane label and the value (limit {limit:.0f} mm)"))


def _src(touches: Touches) -> str:
    """The touches' file for messages."""
    return touches.source or "the touches"


SIDE_SAMPLE = 20_000
"""The robot's side of the reference plane is the side of the mean flange position of at most
this many of its touches (``every_kth``): a side, not a number that enters the fit."""


def plane_labels(touches: Touches, reference: str | None = None) -> tuple[str, ...]:
    """Plane labels in file order, the reference first."""
    if touches.plane is None:
        if reference is not None:
            raise InputError(f"{_src(touches)}: option reference={reference} given but the "
                             "file has no 'plane' column")
        return ("reference",)
    seen: list[str] = []
    for p in touches.plane:
        if p not in seen:
            seen.append(p)
    if reference is not None:
        if reference not in seen:
            raise InputError(f"{_src(touches)}: option reference={reference}: no touches "
                             f"on it (planes: {', '.join(seen)})")
        seen.remove(reference)
        seen.insert(0, reference)
    return tuple(seen)


def frozen_joints(theta: FloatArray, tol_deg: float = FROZEN_DEG) -> tuple[int, ...]:
    """1-based joints whose readings span less than ``tol_deg`` (deg)."""
    span = np.degrees(np.ptp(theta, axis=0))
    return tuple(int(j) + 1 for j in np.flatnonzero(span < tol_deg))


def _row_of(name: str) -> int:
    return -1 if "." in name else parse_name(name)[1]


def _hold_frozen(problem: PlaneProblem, frozen: tuple[int, ...]) -> list[str]:
    """Parameters of frozen joints' rows to hold, chosen by the null directions.

    Rule: while an undeterminable direction (other than scale) involves a parameter of a
    frozen joint's row, hold that row's parameter with the largest weight in it. Only what
    the frozen joint makes undeterminable is held; the rest is left to the identifiability
    check (and to --auto-fix), which names it.
    """

    rows = {f"{k}{j}" for j in frozen for k in KINDS}
    # analyse with the frozen readings exactly constant: their tiny motion (encoder jitter)
    # must not make a frozen row look determinable
    theta = problem.theta.copy()
    for j in frozen:
        theta[:, j - 1] = theta[:, j - 1].mean()
    problem = replace(problem, theta=theta)
    held: list[str] = []
    for _ in range(5 * len(frozen)):
        ident = identifiability_of(replace(problem, fixed=problem.fixed + tuple(held)))
        pick = None
        for d in ident.null_directions:
            if d.kind == "scale":
                continue
            pick = next((p for p in d.parameters if p in rows), None)
            if pick:
                break
        if pick is None:
            break
        held.append(pick)
    return held


def assemble(robot: Model | RobotDescription, touches: Touches, *, fixed: tuple[str, ...] = (),
             reference: str | None = None, parallel: tuple[str, ...] = (),
             separations: dict[str, float] | None = None,
             plane_sigma: float | None = None, frozen_deg: float = FROZEN_DEG,
             towards: FloatArray | None = None) -> Assembled:
    """Build the identification problem for ``robot`` (Model or RobotDescription).

    Parameters
    ----------
    robot : Model or planecal.robot.describe.RobotDescription
    touches : Touches
        Joint readings (rad) with optional plane labels.
    fixed : names held at their nominal value (robot parameters or ``<label>.e`` etc).
    reference : the plane that carries frame -1 (default: the first in the file).
    parallel : planes known to be parallel to the reference.
    separations : label -> known offset of a parallel plane from the reference (mm, along
        the reference normal, towards the robot positive). Gives the scale.
    plane_sigma : plane/probe noise (mm), passed on to the problem.
    frozen_deg : joints with a smaller reading span never moved (deg).
    towards : a point on the robot side of the reference plane, base frame (descriptions).
    """
    separations = dict(separations or {})
    labels = plane_labels(touches, reference)
    for lab in (*parallel, *separations):
        if lab not in labels[1:]:
            raise InputError(f"plane '{lab}' is not a non-reference plane of {touches.source} "
                             f"(planes: {', '.join(labels)})")
    for lab in separations:
        if lab not in parallel:
            raise InputError(f"a known separation needs a parallel plane: declare it "
                             f"parallel (option parallel={lab})")
    where = {lab: k for k, lab in enumerate(labels)}
    plane_of = (np.zeros(touches.count, dtype=np.intp) if touches.plane is None else
                np.fromiter(map(where.__getitem__, touches.plane), dtype=np.intp,
                            count=touches.count))
    notes: list[str] = []
    conversion: Conversion | None = None
    if isinstance(robot, Model):
        model = robot
        if touches.theta.shape[1] != model.n_joints:
            raise InputError(f"{_src(touches)}: {touches.theta.shape[1]} joints but the model "
                             f"has {model.n_joints}")
        tips = tip_position(model.params, touches.theta)
    else:
        desc = robot
        if touches.theta.shape[1] != desc.n_joints:
            raise InputError(f"{_src(touches)}: {touches.theta.shape[1]} joints but the robot "
                             f"description has {desc.n_joints}")
        ref = description_fk(desc, touches.theta[plane_of == 0])  # the reference's own tips
        if len(ref) < 3:
            raise InputError(f"{_src(touches)}: the reference plane '{labels[0]}' needs at "
                             "least 3 touches to fit it")
        n_ref, e_ref, rms_ref = fit_plane_points(ref)
        if towards is None:  # the flange lies on the robot's side of the plane (its mean
            # decides only the side: every k-th reference touch, at most SIDE_SAMPLE)
            on_ref = every_kth(np.flatnonzero(plane_of == 0), SIDE_SAMPLE)
            flange = description_fk(replace(desc, tool=np.zeros(3)), touches.theta[on_ref])
            towards = flange.mean(axis=0)
        conversion = to_identification(desc, n_ref, n_ref * e_ref, towards=towards)
        model = conversion.model
        notes += list(conversion.notes)
        notes.append(f"reference plane '{labels[0]}' fitted to the nominal tip points "
                     f"({rms_ref:.3f} mm RMS); base case: {conversion.case}")
        tips = tip_position(model.params, touches.theta)
    fits = {}
    specs: list[PlaneSpec] = []
    for k, lab in enumerate(labels):
        pts = tips[plane_of == k]
        if len(pts) < 3:
            raise InputError(f"{_src(touches)}: plane '{lab}' has {len(pts)} touches; at least "
                             "3 are needed")
        n, e, rms = fit_plane_points(pts)
        if n[2] < 0:
            n, e = -n, -e
        fits[lab] = (n, e, rms)
        if k == 0:
            continue
        ang = np.degrees(np.arccos(min(1.0, abs(n[2]))))
        if ang < PARALLEL_PLANES_DEG and lab not in parallel:
            notes.append(f"plane '{lab}' is within {ang:.2f} deg of parallel to the reference; "
                         f"if it is truly parallel say so (option parallel={lab})")
        if lab in separations:
            _check_separation(lab, labels[0], separations[lab], float(e))
        specs.append(PlaneSpec(label=lab, normal=n, offset=e, parallel=lab in parallel,
                               offset_known=separations.get(lab)))
    frozen = frozen_joints(touches.theta, frozen_deg)
    base_problem = PlaneProblem(model=model, theta=touches.theta, fixed=tuple(fixed),
                                plane_sigma=plane_sigma, plane_of=plane_of if specs else None,
                                planes=tuple(specs))
    held = _hold_frozen(base_problem, frozen) if frozen else []
    for j in frozen:
        row = [nm for nm in held if nm.endswith(str(j)) and _row_of(nm) == j]
        notes.append(f"joint {j} never moves (reading span < {frozen_deg:g} deg): its offset "
                     f"cannot be separated from its neighbours' parameters; held at nominal: "
                     f"{', '.join(row) or 'nothing needed'}")
    problem = PlaneProblem(model=model, theta=touches.theta, fixed=tuple(fixed) + tuple(held),
                           plane_sigma=plane_sigma, plane_of=plane_of if specs else None,
                           planes=tuple(specs))
    return Assembled(problem=problem, labels=labels, conversion=conversion,
                     frozen_joints=frozen, held=tuple(held), notes=tuple(notes),
                     plane_fits=fits, tips=tips)
