"""Simulated plane touches of any robot description: a true robot, planes in its base frame.

The description counterpart of ``planecal.data.simulate`` (which serves the identification
model of the PUMA 560 with its closed-form inverse kinematics). Here:

- the true robot is the description with random errors (``perturb``: joint zeros, link
  lengths, twists and the probe point, each drawn from a stated std, seeded) or one given;
- the planes are ``planecal.data.planespec.PlaneDef`` in the base frame; the probe comes
  from the robot's side (``robot_side``: the side from which random postures reach the
  plane with the probe pointing into it);
- touch targets are a grid and/or uniform random points of each plane's region, the probe
  axis tilted from the inward normal by up to ``tilt_max_deg`` with a random azimuth, and
  the spin about the probe axis from the nearest random posture;
- every target is reached by numerical inverse kinematics of the *true* robot
  (``planecal.data.numik``: vectorised damped least squares within the joint limits);
  an unreachable target is retried with new probe tilts; an unreachable grid target is an
  error naming it, an unreachable random target is replaced by a new random point;
- then Gaussian tip noise (along the plane's u, v and normal) and joint-reading noise.

Lengths mm, angles rad inside; ``ErrorStd`` is in mm and deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

from planecal.data.defaults import ErrorStd
from planecal.data.numik import pose, random_readings, reach, solve
from planecal.data.planespec import PlaneDef
from planecal.errors import PlanecalError
from planecal.robot.describe import (
    RobotDescription,
    description_fk,
    description_frames,
    from_modified_dh,
    from_standard_dh,
    rot_x,
    rot_y,
    rot_z,
    trans,
)

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

SIDE_BANK = 20000
"""Random postures used to find the robot's side of a plane and its default region."""
SLAB_MM = 30.0
"""Postures whose tip is within this of a plane count as touching it (side, region)."""
AXIS_RETRIES = 8
"""Probe tilts tried for a target before it is given up."""


class SimulationError(PlanecalError):
    """The touches cannot be simulated as asked (a target out of reach)."""


def perturb(desc: RobotDescription, std: ErrorStd, rng: np.random.Generator) -> RobotDescription:
    """The description with random errors: the true robot of a simulation.

    A DH table gets errors in every theta_offset (joint zero), d and a (lengths), alpha
    (twist; and beta, the twist about y, for standard DH, so that parallel axes can tilt);
    the probe point gets its own. A URDF/general description gets a small translation and
    rotation after every link transform. The base transform is kept: the base frame is the
    robot's own.
    """
    n = desc.n_joints
    zero = np.radians(std.joint_zero_deg) * rng.normal(size=n)
    tool = desc.tool + std.tool_mm * rng.normal(size=3)
    name = f"{desc.name} + random errors"
    if desc.table is not None and desc.convention in ("standard_dh", "modified_dh"):
        t = np.array(desc.table, dtype=float)
        t[:, 0] += zero
        t[:, 1:3] += std.length_mm * rng.normal(size=(n, 2))
        t[:, 3] += np.radians(std.twist_deg) * rng.normal(size=n)
        if desc.convention == "standard_dh":
            t[:, 4] += np.radians(std.twist_deg) * rng.normal(size=n)
            return from_standard_dh(name, t, tool, signs=desc.signs, base=desc.base,
                                    joint_limits=desc.joint_limits,
                                    ball_radius=desc.ball_radius, source=desc.source)
        return from_modified_dh(name, t[:, :4], tool, signs=desc.signs, base=desc.base,
                                joint_limits=desc.joint_limits, ball_radius=desc.ball_radius,
                                source=desc.source)
    fixed = np.array(desc.fixed)
    tw = np.radians(std.twist_deg)
    for j in range(1, n + 1):
        d = std.length_mm * rng.normal(size=3)
        r = tw * rng.normal(size=3)
        fixed[j] = fixed[j] @ trans(*d) @ rot_z(r[2]) @ rot_y(r[1]) @ rot_x(r[0])
    return replace(desc, name=name, fixed=fixed, offsets=desc.offsets + zero, tool=tool)


# ---------------------------------------------------------------------------------------
# planes: the robot's side and the reachable region
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TouchSide:
    """How a plane is touched: inward normal, in-plane axes, region centre and extent."""

    plane: PlaneDef
    inward: FloatArray  # (3,) unit, pointing from the robot into the plane
    u: FloatArray
    v: FloatArray
    center: FloatArray  # (3,) mm on the plane
    region: FloatArray  # (2,) mm along u, v

    def describe(self) -> str:
        c = ", ".join(f"{x:.0f}" for x in self.center)
        return (f"{self.plane.describe()}; region {self.region[0]:.0f} x {self.region[1]:.0f} "
                f"mm around ({c}) mm")


def robot_side(desc: RobotDescription, plane: PlaneDef, tilt_max_deg: float,
               rng: np.random.Generator) -> TouchSide:
    """The side the robot touches ``plane`` from, and its region (given or reachable).

    The robot's side is the side of its shoulder at zero readings: the point of joint 2's
    axis nearest the origin of joint 3 (where the link to joint 3 leaves it; a DH origin of
    joint 2 itself can lie far from the metal, e.g. 263 mm below the Motoman's base, whose
    first two axes are 15 deg apart). Only when the shoulder lies on the plane, random
    postures within the joint limits whose tip is within SLAB_MM of the plane and whose
    probe axis points into it (within ``tilt_max_deg`` of the normal) are counted for
    either sign of the normal, and the side with more wins. Without a given ``center`` /
    ``region``, the region is the middle 60% (20th to 80th percentile, per axis) of the
    reaching
    postures' tips and its centre their median.
    """
    q = random_readings(desc, SIDE_BANK, rng)
    p = pose(desc, q)
    dist = plane.distance(p.tip)
    near = np.abs(np.abs(dist) - (desc.ball_radius or 0.0)) < SLAB_MM
    cos_t = math.cos(math.radians(tilt_max_deg))
    shoulder = _shoulder(desc)
    at = float(plane.distance(shoulder)[0])
    signs = (1.0, -1.0) if abs(at) < 1.0 else (math.copysign(1.0, at),)
    best: tuple[int, FloatArray, BoolArray] | None = None
    for sign in signs:
        inward = -sign * plane.normal  # robot on the +sign side
        hit = near & (sign * dist > 0) & (p.axis @ inward >= cos_t)
        if best is None or hit.sum() > best[0]:
            best = (int(hit.sum()), inward, hit)
    assert best is not None
    count, inward, hit = best
    u, v = plane.axes()
    if plane.center is None or plane.region is None:
        if count < 5:
            raise SimulationError(
                f"plane {plane.describe()}: the robot cannot reach it with the probe pointing "
                f"into it (within {tilt_max_deg:g} deg of the normal) in {SIDE_BANK} random "
                "postures; check the plane, or give its center and region")
        tips = p.tip[hit]
        cu, cv = tips @ u, tips @ v
        center = plane.center if plane.center is not None else (
            plane.point + (np.median(cu) - plane.point @ u) * u
            + (np.median(cv) - plane.point @ v) * v)
        region = plane.region if plane.region is not None else np.clip(
            [np.subtract(*np.percentile(cu, [80, 20])), np.subtract(*np.percentile(cv, [80, 20]))],
            50.0, 2000.0)
    else:
        center, region = plane.center, plane.region
    return TouchSide(plane=plane, inward=inward, u=u, v=v, center=np.asarray(center, float),
                     region=np.asarray(region, float))


def _shoulder(desc: RobotDescription) -> FloatArray:
    """(3,) mm, base frame: the point of joint 2's axis nearest joint 3's origin at zero
    readings (a one-joint chain: joint 1's origin)."""
    fr = description_frames(desc, np.zeros((1, desc.n_joints)))[:, 0]
    if desc.n_joints < 2:
        return fr[0, :3, 3].copy()
    o1, z1, o2 = fr[1, :3, 3], fr[1, :3, 2], fr[2, :3, 3]
    return o1 + ((o2 - o1) @ z1) * z1


def probe_axes(side: TouchSide, count: int, tilt_max_deg: float,
               rng: np.random.Generator) -> FloatArray:
    """(count, 3) probe axes into the plane: tilt uniform in [0, tilt_max], azimuth uniform."""
    t = rng.uniform(0.0, math.radians(tilt_max_deg), count)
    az = rng.uniform(0.0, 2 * math.pi, count)
    return (np.cos(t)[:, None] * side.inward
            + np.sin(t)[:, None] * (np.cos(az)[:, None] * side.u + np.sin(az)[:, None] * side.v))


def grid_points(side: TouchSide, rows: int, cols: int) -> FloatArray:
    """(rows * cols, 3) cell centres of the region (u inner, v outer), base frame, mm."""
    a = (np.arange(cols) + 0.5) / max(cols, 1) - 0.5
    b = (np.arange(rows) + 0.5) / max(rows, 1) - 0.5
    gb, ga = np.meshgrid(b, a, indexing="ij")
    return (side.center + (ga.ravel() * side.region[0])[:, None] * side.u
            + (gb.ravel() * side.region[1])[:, None] * side.v)


def random_points(side: TouchSide, count: int, rng: np.random.Generator) -> FloatArray:
    ab = rng.uniform(-0.5, 0.5, size=(count, 2)) * side.region
    return side.center + ab[:, :1] * side.u + ab[:, 1:] * side.v


# ---------------------------------------------------------------------------------------
# simulation
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DescSimulation:
    """Simulated touches of a description (m touches on several planes).

    Attributes
    ----------
    theta_true, theta_read : (m, n) rad, true readings and readings with joint noise
    plane : (m,) labels
    target : (m, 3) mm, noise-free surface point on the plane (base frame)
    tip_true : (m, 3) mm, the true probe point (ball centre) with the tip noise
    is_grid : (m,) bool
    replaced : random targets that were out of reach and replaced by new points
    sides : the planes as touched
    """

    theta_true: FloatArray
    theta_read: FloatArray
    plane: tuple[str, ...]
    target: FloatArray
    tip_true: FloatArray
    is_grid: BoolArray
    replaced: int
    sides: tuple[TouchSide, ...]

    @property
    def count(self) -> int:
        return self.theta_true.shape[0]


def _centre(desc: RobotDescription, side: TouchSide, surface: FloatArray) -> FloatArray:
    """Probe point (ball centre) touching the surface point: off it by the ball radius."""
    return surface - (desc.ball_radius or 0.0) * side.inward


def _reach_points(desc: RobotDescription, side: TouchSide, tips: FloatArray, tilt: float,
                  rng: np.random.Generator) -> tuple[FloatArray, BoolArray]:
    """Reach every tip with a random probe tilt, retrying failures with new tilts."""
    q = np.full((len(tips), desc.n_joints), np.nan)
    ok = np.zeros(len(tips), bool)
    for _ in range(AXIS_RETRIES):
        todo = np.flatnonzero(~ok)
        if todo.size == 0:
            break
        th, good = reach(desc, tips[todo], probe_axes(side, todo.size, tilt, rng), rng)
        q[todo[good]], ok[todo[good]] = th[good], True
    return q, ok


def _noise(side: TouchSide, count: int, plane_noise_mm: tuple[float, float, float],
           rng: np.random.Generator) -> FloatArray:
    s = rng.normal(size=(count, 3)) * np.asarray(plane_noise_mm)
    return s[:, :1] * side.u + s[:, 1:2] * side.v + s[:, 2:] * side.inward


def simulate_description(
    true: RobotDescription, sides: tuple[TouchSide, ...], rng: np.random.Generator, *,
    grid: tuple[int, int] = (0, 0), random: int = 0, tilt_max_deg: float = 45.0,
    plane_noise_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    joint_noise_rad: float | FloatArray = 0.0,
) -> DescSimulation:
    """Touches of ``true`` on every plane: ``grid`` (rows, cols) and ``random`` per plane."""
    parts = []
    replaced = 0
    for side in sides:
        g = grid_points(side, *grid) if grid[0] * grid[1] else np.zeros((0, 3))
        surf = np.vstack([g, random_points(side, random, rng)])
        is_grid = np.r_[np.ones(len(g), bool), np.zeros(random, bool)]
        tips = _centre(true, side, surf) + _noise(side, len(surf), plane_noise_mm, rng)
        q, ok = _reach_points(true, side, tips, tilt_max_deg, rng)
        bad = np.flatnonzero(is_grid & ~ok)
        if bad.size:
            pts = "; ".join(", ".join(f"{x:.0f}" for x in surf[k]) for k in bad[:3])
            raise SimulationError(
                f"plane '{side.plane.label}': {bad.size} of {len(g)} grid targets out of reach "
                f"of the robot (joint limits, tilt <= {tilt_max_deg:g} deg), e.g. at ({pts}) "
                "mm; give a smaller region or another center in the planes file, or a "
                "smaller --tilt-max-deg")
        for _ in range(30):
            todo = np.flatnonzero(~ok)
            if todo.size == 0:
                break
            replaced += todo.size
            surf[todo] = random_points(side, todo.size, rng)
            tips[todo] = (_centre(true, side, surf[todo])
                          + _noise(side, todo.size, plane_noise_mm, rng))
            th, good = _reach_points(true, side, tips[todo], tilt_max_deg, rng)
            q[todo[good]], ok[todo[good]] = th[good], True
        if not ok.all():
            raise SimulationError(
                f"plane '{side.plane.label}': random targets out of reach; give a smaller "
                "region or another center in the planes file")
        parts.append((q, [side.plane.label] * len(q), surf, tips, is_grid))
    return _pack(parts, replaced, sides, joint_noise_rad, rng)


def _pack(parts: list, replaced: int, sides: tuple[TouchSide, ...],
          joint_noise_rad: float | FloatArray, rng: np.random.Generator) -> DescSimulation:
    theta = np.vstack([p[0] for p in parts])
    noise = np.broadcast_to(np.asarray(joint_noise_rad, float), (theta.shape[1],))
    return DescSimulation(
        theta_true=theta, theta_read=theta + rng.normal(size=theta.shape) * noise,
        plane=tuple(lab for p in parts for lab in p[1]),
        target=np.vstack([p[2] for p in parts]), tip_true=np.vstack([p[3] for p in parts]),
        is_grid=np.concatenate([p[4] for p in parts]), replaced=replaced, sides=sides)


def simulate_plan(
    true: RobotDescription, nominal: RobotDescription, sides: tuple[TouchSide, ...],
    readings: FloatArray, labels: tuple[str, ...], rng: np.random.Generator, *,
    plane_noise_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
    joint_noise_rad: float | FloatArray = 0.0,
) -> DescSimulation:
    """Touches of ``true`` at planned poses (nominal readings on labelled planes).

    The operator teaches each planned pose: the true robot touches the plane at the point
    the nominal robot would (the nominal tip projected onto the plane) with the nominal
    probe axis, starting from the planned readings (numerical IK of the true robot).
    """
    by_label = {s.plane.label: s for s in sides}
    missing = sorted(set(labels) - set(by_label))
    if missing:
        raise SimulationError(f"the poses name plane '{missing[0]}', which is not among the "
                              f"planes given ({', '.join(by_label)})")
    readings = np.atleast_2d(readings)
    p = pose(nominal, readings)
    q = np.full(readings.shape, np.nan)
    surf = np.zeros((len(readings), 3))
    tips = np.zeros((len(readings), 3))
    lab_arr = np.array(labels)
    for lab, side in by_label.items():
        k = np.flatnonzero(lab_arr == lab)
        if k.size == 0:
            continue
        on = p.tip[k] + (nominal.ball_radius or 0.0) * side.inward  # surface point
        surf[k] = on - side.plane.distance(on)[:, None] * side.plane.normal
        tips[k] = (_centre(true, side, surf[k])
                   + _noise(side, k.size, plane_noise_mm, rng))
        th, ok = solve(true, tips[k], p.axis[k], readings[k])
        if not ok.all():  # far from the plan: start from random postures instead
            bad = np.flatnonzero(~ok)
            th2, ok2 = reach(true, tips[k[bad]], p.axis[k[bad]], rng)
            th[bad[ok2]], ok[bad] = th2[ok2], ok2
        if not ok.all():
            rows = ", ".join(str(int(i) + 1) for i in k[~ok][:5])
            raise SimulationError(f"planned pose(s) {rows} on plane '{lab}' cannot be "
                                  "reached by the true robot")
        q[k] = th
    return _pack([(q, list(labels), surf, tips, np.zeros(len(q), bool))], 0, sides,
                 joint_noise_rad, rng)


def tips_in_base(desc: RobotDescription, readings: FloatArray) -> FloatArray:
    """(m, 3) probe points of ``desc`` in its base frame (mm)."""
    return description_fk(desc, readings)
