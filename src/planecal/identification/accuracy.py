"""3-D accuracy of a robot model against external point measurements (laser tracker).

An instrument (e.g. a Leica laser tracker) reports the position ``y_i`` (mm, instrument
frame I) of a marker rigidly attached to the last link, at joint readings ``theta_i``. Neither
the instrument frame nor the marker position on the last link is known. A model is scored by
fitting both, jointly, by least squares::

    y_i  ~  R (F_i c + f_i) + t,        F_i, f_i = rotation, origin of the last frame (model)

with ``(R, t)`` the instrument-from-model rigid transform (6 dof) and ``c`` (3,) the marker in
the last frame (mm). The 3-D RMS of the residuals is the model's accuracy; the distances
between all pairs of marker points (model against instrument) give a frame-free check.

The fit starts from the closed-form rigid fit (Kabsch, ``core.pointmodel.rigid_fit``) of
the flange origins with ``c = 0`` and is finished by Gauss-Newton on 9 parameters (rotation
increment,
translation, marker). When the tool orientation barely changes (a fixed-orientation grid) the
marker is nearly unobservable: the steps are minimum-norm (``lstsq``), the marker then stays
near the least-squares value closest to the flange origin, and its std is large. The RMS is
unaffected: the ill-determined direction does not change the residuals.

Every function is pure (numpy in, frozen dataclasses out). Lengths mm, angles rad, joint
readings rad (the CSV files hold degrees: convert with ``np.radians`` or read them with
``planecal.data.io.read_touches``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planecal.core.kinematics import chain
from planecal.core.model import Model
from planecal.core.pointmodel import rigid_fit
from planecal.errors import InputError
from planecal.identification.crosscheck import distance_stats
from planecal.robot.describe import RobotDescription, description_frames

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "ExternalFit", "AccuracyReport", "flange_poses", "fit_external_points",
    "accuracy", "accuracy_of_poses", "marker_points", "check_point_set",
]


@dataclass(frozen=True)
class ExternalFit:
    """Least-squares fit of the instrument frame and the marker offset.

    Attributes
    ----------
    rotation : (3, 3)
        Instrument-from-model rotation R.
    translation : (3,) mm
        Instrument-from-model translation t.
    marker : (3,) mm
        Marker position ``c`` in the last (flange) frame of the model.
    marker_std : (3,) mm
        One-sigma of ``marker`` from s^2 (J^T J)^+ with s^2 = RSS / (3m - 9) (pseudo-inverse:
        a direction the poses cannot determine gets a large but finite value).
    frame_std : (6,)
        One-sigma of the frame: rotation increments (rad, about the instrument axes), then
        translation (mm).
    residuals : (m, 3) mm
        Measured minus fitted points, instrument frame.
    model_points : (m, 3) mm
        Marker points of the model in its own base frame, ``F_i c + f_i``.
    iterations : int
    converged : bool
    """

    rotation: FloatArray
    translation: FloatArray
    marker: FloatArray
    marker_std: FloatArray
    frame_std: FloatArray
    residuals: FloatArray
    model_points: FloatArray
    iterations: int
    converged: bool

    @property
    def transform(self) -> FloatArray:
        """(4, 4) instrument-from-model transform (mm)."""
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = self.rotation, self.translation
        return t


@dataclass(frozen=True)
class AccuracyReport:
    """Accuracy of a model at m measured points (all values in mm).

    Attributes
    ----------
    n_points : int
    rms_mm : float
        3-D RMS of the residual vectors, sqrt(mean |r_i|^2).
    max_mm : float
        Largest |r_i|.
    per_axis_rms_mm : (3,)
        RMS of the x, y, z residual components (instrument frame).
    interdistance_rms_mm, interdistance_max_mm, interdistance_mean_mm : float
        RMS, max |.| and mean of the differences between all m (m - 1) / 2 pairwise
        distances of the model's marker points and of the measured points (frame-free).
    fit : ExternalFit
    """

    n_points: int
    rms_mm: float
    max_mm: float
    per_axis_rms_mm: FloatArray
    interdistance_rms_mm: float
    interdistance_max_mm: float
    interdistance_mean_mm: float
    fit: ExternalFit

    @property
    def residuals(self) -> FloatArray:
        """(m, 3) per-point residuals, mm."""
        return self.fit.residuals

    def as_dict(self) -> dict:
        """Plain numbers (JSON-friendly)."""
        return {
            "n_points": self.n_points, "rms_mm": self.rms_mm, "max_mm": self.max_mm,
            "per_axis_rms_mm": [float(v) for v in self.per_axis_rms_mm],
            "interdistance_rms_mm": self.interdistance_rms_mm,
            "interdistance_max_mm": self.interdistance_max_mm,
            "interdistance_mean_mm": self.interdistance_mean_mm,
            "marker_mm": [float(v) for v in self.fit.marker],
            "marker_std_mm": [float(v) for v in self.fit.marker_std],
        }


# ---------------------------------------------------------------------------------------
# flange poses of a model
# ---------------------------------------------------------------------------------------
def flange_poses(robot, theta: FloatArray) -> FloatArray:
    """(m, 4, 4) pose of the last frame at joint readings ``theta`` (m, n), rad.

    ``robot`` is a ``planecal.describe.RobotDescription`` (base frame; readings go through
    its joint signs and offsets) or a ``planecal.model.Model`` (identification form, frame
    -1; its joint angles are the readings). Either way the frame is rigidly attached to the
    last link, which is all the marker fit needs.
    """

    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    if isinstance(robot, RobotDescription):
        if theta.shape[1] != robot.n_joints:
            raise ValueError(f"theta has {theta.shape[1]} joints, the robot {robot.n_joints}")
        return description_frames(robot, theta)[-1].copy()
    if isinstance(robot, Model):
        ch = chain(robot.params, theta)
        out = np.zeros((theta.shape[0], 4, 4))
        out[:, :3, :3] = ch.tip_rotation
        out[:, :3, 3] = ch.tip
        out[:, 3, 3] = 1.0
        return out
    raise TypeError(f"robot must be a RobotDescription or a Model, got {type(robot).__name__}")


def marker_points(poses: FloatArray, marker: FloatArray) -> FloatArray:
    """(m, 3) marker points ``F_i c + f_i`` for flange poses (m, 4, 4) and marker (3,), mm."""
    poses = np.asarray(poses, dtype=float)
    return poses[:, :3, :3] @ np.asarray(marker, dtype=float) + poses[:, :3, 3]


# ---------------------------------------------------------------------------------------
# the fit
# ---------------------------------------------------------------------------------------
def _skew(v: FloatArray) -> FloatArray:
    """(m, 3, 3) cross-product matrices of (m, 3) vectors."""
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _rotvec(w: FloatArray) -> FloatArray:
    """(3, 3) rotation of the rotation vector ``w`` (rad), Rodrigues."""
    th = float(np.linalg.norm(w))
    if th < 1e-15:
        return np.eye(3)
    k = _skew(w / th)
    return np.eye(3) + np.sin(th) * k + (1 - np.cos(th)) * (k @ k)


MIN_POINTS = 4
"""The fit has 9 parameters (instrument frame 6, marker 3) and each point gives 3
coordinates: 4 points leave 3 residual degrees of freedom, the fewest that score anything."""
SAME_POINT_MM = 1e-6
"""Measured points closer than this (RMS about their mean, mm) are one point."""
LINE_RATIO = 1e-6
"""Measured points whose second principal spread is below this fraction of the first lie
on one line."""


def check_point_set(poses: FloatArray, points: FloatArray, source: str = "the points"
                    ) -> None:
    """Refuse a point set that cannot score a model (one ``InputError`` line).

    - fewer than ``MIN_POINTS`` points, or fewer than ``MIN_POINTS`` different (pose, point)
      rows (a repeated row adds no information: 212 copies of one row are one point);
    - measured points that are all one point, or all on one line: a rigid instrument frame
      is fixed by three points not on one line (points on one plane are enough), and
      without that its rotation is not determined and any RMS, even 0, means nothing.
    """
    m = points.shape[0]
    if m < MIN_POINTS:
        raise InputError(
            f"{source}: {m} measured point(s); the fit has 9 parameters (the instrument "
            f"frame, 6, and the marker on the last link, 3) and needs at least {MIN_POINTS} "
            "points (3 coordinates each) to leave a residual to score; measure more points")
    rows = np.hstack([poses.reshape(m, -1), points])
    distinct = np.unique(rows, axis=0).shape[0]
    if distinct < MIN_POINTS:
        raise InputError(
            f"{source}: only {distinct} different rows (joint readings and point) among "
            f"{m}; the 9 fitted parameters of frame and marker need at least {MIN_POINTS} "
            "different points")
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False) / np.sqrt(m)
    if s[0] <= SAME_POINT_MM:
        raise InputError(
            f"{source}: all {m} measured points are the same point (within {SAME_POINT_MM:g} "
            "mm): they cannot fix the instrument frame; measure points spread through the "
            "workspace")
    if s[1] <= LINE_RATIO * s[0]:
        raise InputError(
            f"{source}: the {m} measured points all lie on one line: the instrument frame's "
            "rotation about it is not determined; measure points that are not on one line "
            "(spread in at least two directions)")


def fit_external_points(poses: FloatArray, points: FloatArray, *, max_iter: int = 100,
                        tol: float = 1e-12, marker0: FloatArray | None = None,
                        source: str = "the points") -> ExternalFit:
    """Fit the instrument frame (6 dof) and the marker on the last link (3) to points.

    Parameters
    ----------
    poses : (m, 4, 4)
        Last-frame poses of the model (``flange_poses``), mm.
    points : (m, 3)
        Measured marker points in the instrument frame, mm. At least 4 different points,
        not all on one line (``check_point_set``: ``InputError`` otherwise).
    max_iter, tol
        Gauss-Newton iteration limit and relative step tolerance.
    marker0 : (3,) mm, optional
        Start of the marker (default 0: the flange origin).
    source : str
        What the points are (a file name), for the error messages.
    """
    poses = np.asarray(poses, dtype=float)
    y = np.asarray(points, dtype=float)
    m = y.shape[0]
    if poses.shape != (m, 4, 4) or y.shape != (m, 3):
        raise ValueError(f"poses must be (m, 4, 4) and points (m, 3); got {poses.shape}, "
                         f"{y.shape}")
    check_point_set(poses, y, source)

    Fr = poses[:, :3, :3]
    c = np.zeros(3) if marker0 is None else np.asarray(marker0, dtype=float).copy()
    R, t = rigid_fit(marker_points(poses, c), y)
    scale = max(1.0, float(np.sqrt(np.mean(np.sum((y - y.mean(0)) ** 2, axis=1)))))
    converged = False
    it = 0
    for it in range(1, max_iter + 1):  # noqa: B007 (it is reported)
        p = marker_points(poses, c)
        rp = p @ R.T  # R p_i
        r = y - (rp + t)
        # model = exp(w) R p + t: d/dw = -[R p]x, d/dt = I, d/dc = R F_i
        J = np.zeros((m, 3, 9))
        J[:, :, 0:3] = -_skew(rp)
        J[:, :, 3:6] = np.eye(3)
        J[:, :, 6:9] = R @ Fr
        Jf = J.reshape(3 * m, 9)
        # column scaling: rotations (rad) by the lever of the point cloud
        cs = np.array([scale] * 3 + [1.0] * 6)
        step = np.linalg.lstsq(Jf * cs, r.reshape(-1), rcond=1e-10)[0] * cs
        R = _rotvec(step[:3]) @ R
        t = t + step[3:6]
        c = c + step[6:9]
        if np.linalg.norm(step[3:]) < tol * scale and np.linalg.norm(step[:3]) < tol:
            converged = True
            break
    p = marker_points(poses, c)
    rp = p @ R.T
    r = y - (rp + t)
    J = np.zeros((m, 3, 9))
    J[:, :, 0:3] = -_skew(rp)
    J[:, :, 3:6] = np.eye(3)
    J[:, :, 6:9] = R @ Fr
    Jf = J.reshape(3 * m, 9)
    dof = max(3 * m - 9, 1)
    s2 = float(np.sum(r**2)) / dof
    cov = s2 * np.linalg.pinv(Jf.T @ Jf, rcond=1e-14)
    std = np.sqrt(np.clip(np.diag(cov), 0, None))
    return ExternalFit(rotation=R, translation=t, marker=c, marker_std=std[6:9],
                       frame_std=std[:6], residuals=r, model_points=p, iterations=it,
                       converged=converged)


def accuracy_of_poses(poses: FloatArray, points: FloatArray, **kw) -> AccuracyReport:
    """``AccuracyReport`` of flange poses (m, 4, 4) against measured points (m, 3), mm."""

    fit = fit_external_points(poses, points, **kw)
    r = fit.residuals
    norms = np.linalg.norm(r, axis=1)
    d_rms, d_max, d_mean = distance_stats(fit.model_points, np.asarray(points, dtype=float))
    return AccuracyReport(
        n_points=int(r.shape[0]), rms_mm=float(np.sqrt(np.mean(norms**2))),
        max_mm=float(norms.max()), per_axis_rms_mm=np.sqrt(np.mean(r**2, axis=0)),
        interdistance_rms_mm=d_rms, interdistance_max_mm=d_max, interdistance_mean_mm=d_mean,
        fit=fit)


def accuracy(robot, theta: FloatArray, points: FloatArray, **kw) -> AccuracyReport:
    """3-D accuracy of ``robot`` at joint readings ``theta`` (m, n) rad against ``points``.

    ``robot``: a ``RobotDescription`` or an identification ``Model`` (see ``flange_poses``).
    ``points``: (m, 3) measured marker positions, mm, in the instrument's own frame.
    The instrument frame and the marker offset are fitted (``fit_external_points``); the
    measured points are never used for anything but this fit.
    """
    return accuracy_of_poses(flange_poses(robot, theta), points, **kw)
