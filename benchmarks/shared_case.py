"""The shared open-loop case: UR10-like arm, 24 MDH parameters, 700 + 300 simulated points.

numpy only: imported by the planecal side (``.venv``) and by the peer scripts
(``.venv-peers``), so it must never import planecal or a peer.

Set-up, built on the robot of pybotics' calibration example (``examples/calibration.ipynb``)
but not that example: the example fits the 6 joint offsets over joint readings in +-180 deg;
this case perturbs and fits every MDH parameter, over +-60 deg:

- nominal robot: pybotics' ``ur10()`` modified-DH table, rows ``[alpha, a, theta, d]``
  (Craig's convention, link k: ``Rx(alpha) Tx(a) Rz(theta + q_k) Tz(d)``), mm and rad,
  world frame and tool = identity, so the measured point is the flange origin;
- true robot: every one of the 24 parameters perturbed, angles uniform in +-0.1 deg, lengths
  uniform in +-1 mm (``rng = default_rng(seed)``);
- 1000 joint readings uniform in +-60 deg (this case's choice, not the example's +-180 deg),
  the first 700 for calibration and the last 300 as a test set;
- measured points: true flange positions plus N(0, 0.05 mm) on each coordinate.

``identifiable`` gives the 19 combinations of an MDH table that points on axis 6 identify
when the world frame is known: the parameter error of pybotics' example fit (24 MDH, not
identifiable) is scored on them. ``point_metrics`` scores every tool the same way.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

DATA_FILE = Path(__file__).resolve().parent / "data" / "ur10_points.json"

UR10_MDH = np.array([
    [0.0, 0.0, 0.0, 118.0],
    [np.pi / 2, 0.0, np.pi, 0.0],
    [0.0, 612.7, 0.0, 0.0],
    [0.0, 571.6, 0.0, 163.9],
    [-np.pi / 2, 0.0, 0.0, 115.7],
    [np.pi / 2, 0.0, np.pi, 92.2],
])
"""(6, 4) pybotics ``ur10()``: rows [alpha, a, theta, d], mm and rad."""

ANGLE_COLS = (0, 2)
LENGTH_COLS = (1, 3)


def mdh_fk(mdh: FloatArray, q: FloatArray) -> FloatArray:
    """Flange positions (m, 3) mm of an MDH chain ``mdh`` (n, 4) at joint readings q (m, n) rad.

    Vectorised over poses; the loop is over the n links.
    """
    m = q.shape[0]
    R = np.broadcast_to(np.eye(3), (m, 3, 3)).copy()
    p = np.zeros((m, 3))
    for k, (alpha, a, theta, d) in enumerate(mdh):
        # Rx(alpha) Tx(a): p += R x a ; R = R Rx(alpha)
        p = p + a * R[:, :, 0]
        ca, sa = np.cos(alpha), np.sin(alpha)
        rx = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]])
        R = R @ rx
        t = theta + q[:, k]
        c, s = np.cos(t), np.sin(t)
        rz = np.zeros((m, 3, 3))
        rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
        R = R @ rz
        p = p + d * R[:, :, 2]
    return p


def make_case(seed: int = 9, n_poses: int = 1000, n_train: int = 700,
              noise_mm: float = 0.05) -> dict:
    """The shared case as a JSON-ready dict (lists; mm and rad). Deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    true = UR10_MDH.copy()
    n = true.shape[0]
    true[:, list(ANGLE_COLS)] += rng.uniform(-np.radians(0.1), np.radians(0.1), (n, 2))
    true[:, list(LENGTH_COLS)] += rng.uniform(-1.0, 1.0, (n, 2))
    q = rng.uniform(-np.radians(60), np.radians(60), (n_poses, n))
    p_true = mdh_fk(true, q)
    p_meas = p_true + rng.normal(0.0, noise_mm, p_true.shape)
    return {
        "description": "UR10-like open-loop point calibration on the robot of pybotics' "
                       "calibration example (not that example)",
        "convention": "MDH rows [alpha, a, theta, d], link k = Rx(alpha) Tx(a) Rz(theta+q_k) "
                      "Tz(d); mm, rad; world and tool identity; point = flange origin",
        "seed": seed,
        "noise_mm": noise_mm,
        "nominal_mdh": UR10_MDH.tolist(),
        "true_mdh": true.tolist(),
        "q_train": q[:n_train].tolist(),
        "p_train": p_meas[:n_train].tolist(),
        "p_train_true": p_true[:n_train].tolist(),
        "q_test": q[n_train:].tolist(),
        "p_test_true": p_true[n_train:].tolist(),
    }


def write_case(path: Path = DATA_FILE, **kw) -> Path:
    """Write ``make_case(**kw)`` to ``path`` (atomically) and return the path."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(make_case(**kw)))
    os.replace(tmp, path)
    return path


def load_case(path: Path = DATA_FILE) -> dict:
    """Read the case, arrays as numpy arrays; writes it first if missing."""
    if not Path(path).exists():
        write_case(Path(path))
    raw = json.loads(Path(path).read_text())
    return {k: (np.asarray(v, dtype=float) if isinstance(v, list) else v) for k, v in raw.items()}


def identifiable(mdh: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(lengths mm, angles rad) of the 19 identifiable combinations of an MDH (6, 4) table.

    Points on axis 6 leave 5 of the 24 undetermined: theta_6; the split of d_2 + d_3 + d_4
    (parallel axes 2-4); and, at the wrist, (theta_5, d_5, alpha_6, a_6, d_6) only fix the
    flange point relative to axis 5: ``Rz(theta_5) Tz(d_5) Rx(alpha_6) Tx(a_6) [0, 0, d_6]``.
    Kept: alpha_1..5, a_1..5, theta_1..4, d_1, d_2 + d_3 + d_4 and that wrist point (3).
    """
    mdh = np.asarray(mdh, dtype=float)
    al, a, th, d = mdh[5]
    t4, d4 = mdh[4, 2], mdh[4, 3]
    local = np.array([a, -d * np.sin(al), d * np.cos(al)])
    c, s = np.cos(t4), np.sin(t4)
    wrist = np.array([c * local[0] - s * local[1], s * local[0] + c * local[1], d4 + local[2]])
    lengths = np.concatenate([mdh[:5, 1], [mdh[0, 3], mdh[1:4, 3].sum()], wrist])
    angles = np.concatenate([mdh[:5, 0], mdh[:4, 2]])
    return lengths, angles


def param_error(fit: FloatArray, true: FloatArray) -> dict:
    """Largest and RMS error of the identifiable combinations: mm and deg."""
    lf, af = identifiable(fit)
    lt, at = identifiable(true)
    dl, da = lf - lt, np.degrees(np.angle(np.exp(1j * (af - at))))
    return {"len_max_mm": float(np.max(np.abs(dl))), "len_rms_mm": float(np.sqrt(np.mean(dl**2))),
            "ang_max_deg": float(np.max(np.abs(da))),
            "ang_rms_deg": float(np.sqrt(np.mean(da**2)))}


def point_metrics(p_fit_train: FloatArray, p_train: FloatArray, p_fit_test: FloatArray,
                  p_test_true: FloatArray) -> dict:
    """Convention-free accuracy: RMS 3-D residual on the 700 calibration points, and the tip
    error (RMS and max distance, mm) of the fitted model against the true robot on the test set."""
    res = np.linalg.norm(p_fit_train - p_train, axis=1)
    tip = np.linalg.norm(p_fit_test - p_test_true, axis=1)
    return {"rms_mm": float(np.sqrt(np.mean(res**2))),
            "tip_rms_mm": float(np.sqrt(np.mean(tip**2))), "tip_max_mm": float(np.max(tip))}


if __name__ == "__main__":
    print(write_case())
