"""Shared open-loop case with figaroh (Pinocchio): its "full_params" joint-placement model.

Run inside .venv-peers:  .venv-peers/bin/python benchmarks/peers/figaroh_case.py [--repeat N]
(``--serve``: driven round by round by compare.py, see ``_common``).

figaroh cannot express the 24 MDH parameters: its geometric model is six additive offsets
(x, y, z, roll, pitch, yaw) on every joint placement, reduced by QR to the base
(identifiable) set. The robot is the same: joint placement k = Rx(alpha) Tx(a) Rz(theta)
Tz(d) of the MDH row (the Tz commutes with the joint rotation), units m inside figaroh.
Two configurations, both timed from figaroh's QR step (``calculate_base_kinematics_regressor``,
the base parameters) to the converged fit, without the config/CSV/report layers:

- ``example``: figaroh's calibration core as ``BaseCalibration`` runs it: scipy
  ``least_squares(method='lm')`` with finite differences on ``calc_updated_fkm``;
- ``expert``: as a knowledgeable user would: the same LM with the exact Jacobian from
  Pinocchio's frame kinematic regressor (``exact_problem``, ~40 lines of user code).

Parameter error is measured against the truth in figaroh's own base parameters, found by
the same fit on the noise-free points. Prints one JSON line per configuration.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import logging
import warnings

import numpy as np
from _common import load_case, serve
from scipy.optimize import least_squares

warnings.filterwarnings("ignore")
logging.disable(logging.CRITICAL)

import pinocchio as pin  # noqa: E402

with contextlib.redirect_stderr(io.StringIO()):
    from figaroh.calibration.calibration_tools import (  # noqa: E402
        calc_updated_fkm,
        calculate_base_kinematics_regressor,
    )
    from figaroh.calibration.config import unified_to_legacy_config  # noqa: E402


def build_model(mdh: np.ndarray) -> pin.Model:
    """Pinocchio model of an MDH chain (mm, rad) in m, with a 'tool' frame at the flange."""
    model = pin.Model()
    model.name = "ur10_mdh"
    parent = 0
    for k, (alpha, a, theta, d) in enumerate(mdh):
        R = pin.utils.rotate("x", alpha) @ pin.utils.rotate("z", theta)
        t = np.array([a, -np.sin(alpha) * d, np.cos(alpha) * d]) / 1000.0
        jid = model.addJoint(parent, pin.JointModelRZ(), pin.SE3(R, t), f"joint{k + 1}",
                             np.full(1, 1e3), np.full(1, 1e3), np.full(1, -np.pi),
                             np.full(1, np.pi))
        model.appendBodyToJoint(jid, pin.Inertia.Random(), pin.SE3.Identity())
        parent = jid
    model.addFrame(pin.Frame("tool", parent, model.getFrameId("joint6"), pin.SE3.Identity(),
                             pin.FrameType.OP_FRAME))
    return model


class _Robot:
    def __init__(self, model: pin.Model):
        self.model, self.data, self.q0 = model, model.createData(), pin.neutral(model)


def config(robot: _Robot, n_sample: int) -> dict:
    """figaroh calib_config for position-only points, known base and marker (= flange)."""
    unified = {
        "kinematics": {"base_frame": "universe", "tool_frame": "tool"},
        "measurements": {"markers": [{"measurable_dof": [True] * 3 + [False] * 3}]},
        "parameters": {"calibration_level": "full_params", "random_seed": 0},
        "data": {"number_of_samples": n_sample},
    }
    with contextlib.redirect_stdout(io.StringIO()):
        cfg = unified_to_legacy_config(robot, unified)
    cfg.update(known_baseframe=True, known_tipframe=True)
    return cfg


def calibrate(robot: _Robot, q: np.ndarray, p_m: np.ndarray):
    """figaroh's calibration core; q (m, 6) rad, p_m (m, 3) m. Returns (cfg, result)."""
    cfg = config(robot, q.shape[0])
    np.random.seed(0)  # noqa: NPY002 - figaroh draws its random regressor poses from numpy/pinocchio
    pin.seed(0)
    with contextlib.redirect_stdout(io.StringIO()):
        calculate_base_kinematics_regressor(q, robot.model, robot.data, cfg, tol_qr=1e-6)
    meas = p_m.T.flatten("C")

    def cost(var):
        return calc_updated_fkm(robot.model, robot.data, var, q, cfg) - meas

    res = least_squares(cost, np.zeros(len(cfg["param_name"])), method="lm", max_nfev=1000)
    return cfg, res


FULL_AXES = ("d_px", "d_py", "d_pz", "d_phix", "d_phiy", "d_phiz")


def exact_problem(robot: _Robot, q: np.ndarray, cfg: dict):
    """Residual model and its exact Jacobian for figaroh's base parameters (user code).

    figaroh's ``full_params`` model sets joint placement j to ``M_j * SE3(exp3(phi_j), p_j)``
    (``update_joint_placement``). With Pinocchio's frame kinematic regressor ``Reg``
    (LOCAL_WORLD_ALIGNED: the tool origin's velocity in world axes per right-perturbation of
    each joint placement), d tool / d p_j = Reg_v,j R(phi_j)^T and
    d tool / d phi_j = Reg_w,j Jexp3(phi_j) (the right Jacobian of exp3).
    Returns ``fkm(x) -> (m, 3)`` m and ``jac(x) -> (3m, N)`` in figaroh's residual order
    (component, then sample).
    """
    model, data = robot.model, robot.data
    tool = model.getFrameId(cfg["end_frame"])
    spec = []  # (joint id, axis) per parameter
    for nm in cfg["param_name"]:
        axis = next(k for k, ax in enumerate(FULL_AXES) if nm.startswith(ax + "_"))
        spec.append((model.getJointId(nm[len(FULL_AXES[axis]) + 1:]), axis))
    nominal = {j: model.jointPlacements[j].copy() for j in range(1, model.njoints)}
    cache: dict = {}

    def evaluate(x: np.ndarray):
        key = x.tobytes()
        if key in cache:
            return cache[key]
        dx = np.zeros((model.njoints, 6))
        for (j, axis), v in zip(spec, x, strict=True):
            dx[j, axis] += v
        for j in range(1, model.njoints):
            model.jointPlacements[j] = nominal[j] * pin.SE3(pin.exp3(dx[j, 3:]), dx[j, :3])
        pos = np.empty((q.shape[0], 3))
        reg = np.empty((q.shape[0], 3, 6 * (model.njoints - 1)))
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(model, data, qi)
            pos[i] = data.oMf[tool].translation
            reg[i] = pin.computeFrameKinematicRegressor(
                model, data, tool, pin.LOCAL_WORLD_ALIGNED)[:3]
        for j in range(1, model.njoints):
            model.jointPlacements[j] = nominal[j]
        J = np.empty((q.shape[0], 3, len(spec)))
        for k, (j, axis) in enumerate(spec):
            c = 6 * (j - 1)
            if axis < 3:
                J[:, :, k] = reg[:, :, c:c + 3] @ pin.exp3(dx[j, 3:]).T[:, axis]
            else:
                J[:, :, k] = reg[:, :, c + 3:c + 6] @ pin.Jexp3(dx[j, 3:])[:, axis - 3]
        cache.clear()
        cache[key] = (pos, J.transpose(1, 0, 2).reshape(-1, len(spec)))
        return cache[key]

    return (lambda x: evaluate(x)[0]), (lambda x: evaluate(x)[1])


def calibrate_exact(robot: _Robot, q: np.ndarray, p_m: np.ndarray):
    """figaroh as a knowledgeable user runs it: figaroh's QR base parameters, then scipy
    ``least_squares(method='lm')`` with the exact Jacobian of ``exact_problem``."""
    cfg = config(robot, q.shape[0])
    np.random.seed(0)  # noqa: NPY002 - figaroh draws its random regressor poses from numpy/pinocchio
    pin.seed(0)
    with contextlib.redirect_stdout(io.StringIO()):
        calculate_base_kinematics_regressor(q, robot.model, robot.data, cfg, tol_qr=1e-6)
    fkm, jac = exact_problem(robot, q, cfg)
    meas = p_m.T.reshape(-1)
    res = least_squares(lambda x: fkm(x).T.reshape(-1) - meas, np.zeros(len(cfg["param_name"])),
                        jac=jac, method="lm")
    return cfg, res


def predict(robot: _Robot, cfg: dict, x: np.ndarray, q: np.ndarray) -> np.ndarray:
    c = dict(cfg, NbSample=q.shape[0])
    return 1000.0 * calc_updated_fkm(robot.model, robot.data, x, q, c).reshape(3, -1).T


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--serve", action="store_true")
    args = ap.parse_args()
    case = load_case()
    robot = _Robot(build_model(case["nominal_mdh"]))
    truth = _Robot(build_model(case["true_mdh"]))
    qt = case["q_test"]
    tool = truth.model.getFrameId("tool")
    fk = []
    for qi in qt:  # sanity: Pinocchio reproduces the shared FK of the true robot
        pin.framesForwardKinematics(truth.model, truth.data, qi)
        fk.append(1000.0 * truth.data.oMf[tool].translation)
    fk_dev = float(np.max(np.abs(np.array(fk) - case["p_test_true"])))
    q, p = case["q_train"], case["p_train"] / 1000.0
    # truth in figaroh's own base parameters: the same fit on noise-free points
    cfg_t, res_t = calibrate(robot, q, case["p_train_true"] / 1000.0)
    import figaroh
    version = f"figaroh {getattr(figaroh, '__version__', '')}".strip()

    def report(label: str, method: str):
        def rep(fit):
            cfg, res = fit
            names = list(cfg["param_name"])
            err = None
            if names == list(cfg_t["param_name"]):
                d = res.x - res_t.x
                ang = np.array(["phi" in nm for nm in names])
                err = {"len_max_mm": float(np.max(np.abs(d[~ang]))) * 1000.0,
                       "ang_max_deg": float(np.degrees(np.max(np.abs(d[ang]))))}
            return {"tool": f"{version} {label}", "method": method,
                    "versions": f"{version}, pinocchio {pin.__version__}",
                    "n_params": len(names), "param_names": names, "nfev": int(res.nfev),
                    "success": bool(res.success), "param_error": err,
                    "p_fit_train": predict(robot, cfg, res.x, q),
                    "p_fit_test": predict(robot, cfg, res.x, qt), "fk_check_mm": fk_dev}
        return rep

    configs = {
        "example": (lambda: calibrate(robot, q, p),
                    report("example", "QR base set, least_squares lm, FD on calc_updated_fkm")),
        "expert": (lambda: calibrate_exact(robot, q, p),
                   report("expert", "QR base set, least_squares lm, exact Jacobian "
                          "(Pinocchio frame kinematic regressor)")),
    }
    serve(configs, None if args.serve else args.repeat)


if __name__ == "__main__":
    main()
