"""Shared open-loop case with figaroh (Pinocchio): its "full_params" joint-placement model.

Run inside .venv-peers:  .venv-peers/bin/python benchmarks/peers/figaroh_case.py [--repeat N]
(``--serve``: driven round by round by compare.py, see ``_common``; ``--rank``: the span
check below).

figaroh cannot express the 24 MDH parameters: its geometric model is six offsets
(``d_px, d_py, d_pz`` translation, ``d_phix, d_phiy, d_phiz`` rotation vector, in the joint
frame: ``M_j <- M_j * SE3(exp3(phi), p)``) on every joint placement, 36 here, reduced by its
QR step to the base (identifiable) set. The robot is the same: joint placement k =
Rx(alpha) Tx(a) Rz(theta) Tz(d) of the MDH row (the Tz commutes with the joint rotation),
units m inside figaroh; the marker is the 'tool' frame, the origin of joint 6's frame.

What figaroh estimates. ``known_baseframe=True`` only means that figaroh adds no separate
``base_*`` parameters: the offsets of joint 1's placement (universe -> joint 1) *are* a full
6-DOF base frame (with ``known_baseframe=False`` figaroh's own ``add_base_name`` renames
exactly these to ``base_*``). Its QR keeps 5 of them (``d_px, d_py, d_pz, d_phix, d_phiy``
of joint 1; the rotation about axis 1 is the joint-1 zero, carried by joint 2's offsets):
figaroh **estimates the measurement frame**, like planecal (``--rank``: fitted to the
noise-free points moved into a frame 3.7 deg / 175 mm away, the 23 reach 4e-13 mm rms). Its
23 base parameters span the
general model of a position-only marker on axis 6: axes 1..5 as free lines (5 x 4) and the
marker relative to axis 5 (3), in the measurement frame. Against planecal's 22 that is

- 2 more: the tilts of the parallel axes 3 and 4 about their y (``d_phiy_joint3``,
  ``d_phiy_joint4``, Hayati's beta), which MDH and planecal's DH rows cannot express (the
  truth has none);
- 1 fewer: figaroh is **told the marker is on axis 6** (``known_tipframe=True``, no marker
  parameters); planecal estimates its offset from axis 6 along x6 (its ``a6``).

Three configurations, all timed from figaroh's QR step (``calculate_base_kinematics_regressor``,
the base parameters) to the converged fit, without the config/CSV/report layers:

- ``expert`` (**like for like**, the configuration the x20 target is judged against): as a
  knowledgeable user with planecal's information: figaroh's base set, the two parallel-axis
  tilts held (``drop_calibration_parameters``) and the marker's x offset in the tool frame
  estimated (figaroh's ``pEEx_1``, from ``add_pee_name``; = planecal's a6): **22**
  parameters, planecal's parameter set. ``--rank`` checks it: the span of these 22 columns
  of figaroh's Jacobian at the nominal and that of the MDH + world frame + marker-x model
  (planecal's and pybotics ``expert``'s set) together have rank 22. Scipy
  ``least_squares(method='lm')`` with the exact Jacobian from Pinocchio's frame kinematic
  regressor (``exact_problem``, user code; checked against central differences of
  ``calc_updated_fkm``: 4e-10 relative). figaroh's rotation-vector offsets hold the tilts
  only to first order (exp3 of (alpha, 0, theta) is not Rx(alpha) Rz(theta)), so this
  family misses the truth by 0.16 um rms, the residual of its noise-free fit (1.4 % of the
  tip error; the tip rms rises by ~0.05 %).
- ``expert-marker-given``: the same LM and exact Jacobian on figaroh's own 23 base
  parameters, marker given (the earlier ``expert``).
- ``example``: figaroh's calibration core as ``BaseCalibration`` runs it, on the same 23,
  marker given: ``least_squares(method='lm')`` with finite differences on ``calc_updated_fkm``.

Predictions are ``calc_updated_fkm`` of the fitted parameters: the marker in the measurement
frame as the fitted model places it. Parameter error: the fitted parameters against the same
configuration fitted to the noise-free points (the truth in figaroh's own parameters),
largest error over the lengths (mm) and the angles (deg). Prints one JSON line per
configuration.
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
        add_pee_name,
        calc_updated_fkm,
        calculate_base_kinematics_regressor,
        drop_calibration_parameters,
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


PARALLEL_TILTS = ("d_phiy_joint3", "d_phiy_joint4")
"""Base parameters that tilt the parallel axes 3 and 4 about their y (Hayati's beta): not in
the MDH/DH model family planecal and pybotics fit (the truth has none)."""
MARKER = "pEEx_1"
"""The marker's offset along x of the tool (joint 6) frame: planecal's a6, pybotics' tool x."""


def base_set(robot: _Robot, q: np.ndarray, like_for_like: bool) -> dict:
    """figaroh's config with its QR base parameters in ``param_name``; ``like_for_like``:
    the parallel-axis tilts held and the marker x offset added (planecal's 22)."""
    cfg = config(robot, q.shape[0])
    np.random.seed(0)  # noqa: NPY002 - figaroh draws its random regressor poses from numpy/pinocchio
    pin.seed(0)
    with contextlib.redirect_stdout(io.StringIO()):
        calculate_base_kinematics_regressor(q, robot.model, robot.data, cfg, tol_qr=1e-6)
    if like_for_like:
        drop_calibration_parameters(cfg, PARALLEL_TILTS)  # KeyError/ValueError if absent
        add_pee_name(cfg)  # pEEx_1, pEEy_1, pEEz_1 (position measured)
        drop_calibration_parameters(cfg, [n for n in cfg["param_name"]
                                          if n.startswith("pEE") and n != MARKER])
    return cfg


def calibrate(robot: _Robot, q: np.ndarray, p_m: np.ndarray, like_for_like: bool = False):
    """figaroh's calibration core; q (m, 6) rad, p_m (m, 3) m. Returns (cfg, result)."""
    cfg = base_set(robot, q, like_for_like)
    meas = p_m.T.flatten("C")

    def cost(var):
        return calc_updated_fkm(robot.model, robot.data, var, q, cfg) - meas

    res = least_squares(cost, np.zeros(len(cfg["param_name"])), method="lm", max_nfev=1000)
    return cfg, res


FULL_AXES = ("d_px", "d_py", "d_pz", "d_phix", "d_phiy", "d_phiz")


def exact_problem(robot: _Robot, q: np.ndarray, cfg: dict):
    """Residual model and its exact Jacobian for figaroh's parameters (user code).

    figaroh's ``full_params`` model sets joint placement j to ``M_j * SE3(exp3(phi_j), p_j)``
    (``update_joint_placement``) and the marker to ``tool * SE3(I, pEE)``
    (``calc_updated_fkm``, ``pEE{x,y,z}_1``). With Pinocchio's frame kinematic regressor
    ``Reg`` (LOCAL_WORLD_ALIGNED: the tool origin's velocity v and angular velocity w in
    world axes per right-perturbation of each joint placement), the marker at r = R_tool pEE
    from the tool origin moves by v + w x r, so with ``Reg_m = Reg_v - [r]x Reg_w``:
    d marker / d p_j = Reg_m,j R(phi_j)^T, d marker / d phi_j = Reg_m,j Jexp3(phi_j) (the
    right Jacobian of exp3), d marker / d pEE = R_tool.
    Returns ``fkm(x) -> (m, 3)`` m and ``jac(x) -> (3m, N)`` in figaroh's residual order
    (component, then sample).
    """
    model, data = robot.model, robot.data
    tool = model.getFrameId(cfg["end_frame"])
    spec = []  # (joint id, axis) per parameter; joint id 0: the marker offset
    for nm in cfg["param_name"]:
        if nm.startswith("pEE"):
            spec.append((0, "xyz".index(nm[3])))
            continue
        axis = next(k for k, ax in enumerate(FULL_AXES) if nm.startswith(ax + "_"))
        spec.append((model.getJointId(nm[len(FULL_AXES[axis]) + 1:]), axis))
    nominal = {j: model.jointPlacements[j].copy() for j in range(1, model.njoints)}
    cache: dict = {}

    def evaluate(x: np.ndarray):
        key = x.tobytes()
        if key in cache:
            return cache[key]
        dx = np.zeros((model.njoints, 6))  # row 0: the marker offset
        for (j, axis), v in zip(spec, x, strict=True):
            dx[j, axis] += v
        for j in range(1, model.njoints):
            model.jointPlacements[j] = nominal[j] * pin.SE3(pin.exp3(dx[j, 3:]), dx[j, :3])
        pos = np.empty((q.shape[0], 3))
        rot = np.empty((q.shape[0], 3, 3))
        reg = np.empty((q.shape[0], 3, 6 * (model.njoints - 1)))
        for i, qi in enumerate(q):
            pin.framesForwardKinematics(model, data, qi)
            rot[i] = data.oMf[tool].rotation
            r = rot[i] @ dx[0, :3]
            pos[i] = data.oMf[tool].translation + r
            R6 = pin.computeFrameKinematicRegressor(model, data, tool, pin.LOCAL_WORLD_ALIGNED)
            reg[i] = R6[:3] - pin.skew(r) @ R6[3:]
        for j in range(1, model.njoints):
            model.jointPlacements[j] = nominal[j]
        J = np.empty((q.shape[0], 3, len(spec)))
        for k, (j, axis) in enumerate(spec):
            c = 6 * (j - 1)
            if j == 0:
                J[:, :, k] = rot[:, :, axis]
            elif axis < 3:
                J[:, :, k] = reg[:, :, c:c + 3] @ pin.exp3(dx[j, 3:]).T[:, axis]
            else:
                J[:, :, k] = reg[:, :, c + 3:c + 6] @ pin.Jexp3(dx[j, 3:])[:, axis - 3]
        cache.clear()
        cache[key] = (pos, J.transpose(1, 0, 2).reshape(-1, len(spec)))
        return cache[key]

    return (lambda x: evaluate(x)[0]), (lambda x: evaluate(x)[1])


def calibrate_exact(robot: _Robot, q: np.ndarray, p_m: np.ndarray, like_for_like: bool = True,
                    cfg: dict | None = None):
    """figaroh as a knowledgeable user runs it: figaroh's QR base parameters (``base_set``),
    then scipy ``least_squares(method='lm')`` with the exact Jacobian of ``exact_problem``.
    ``cfg``: the base set computed beforehand (the QR step depends only on the robot and the
    poses; the ``expert, QR outside`` row times the fit alone)."""
    cfg = base_set(robot, q, like_for_like) if cfg is None else cfg
    fkm, jac = exact_problem(robot, q, cfg)
    meas = p_m.T.reshape(-1)
    res = least_squares(lambda x: fkm(x).T.reshape(-1) - meas, np.zeros(len(cfg["param_name"])),
                        jac=jac, method="lm")
    return cfg, res


def span_check(case: dict) -> dict:
    """Rank, at the nominal, of the ``expert`` set's columns of figaroh's Jacobian alone and
    together with the MDH + world frame + marker-x model (finite differences of
    ``shared_case.mdh_fk`` with a 7th row [0, a, 0, 0] at q = 0 for the marker, and a small
    rotation + translation for the frame; 15 MDH held as in pybotics ``expert``): equal
    ranks of 22 mean the same parameter set. Also the exact Jacobian against central
    differences of ``calc_updated_fkm`` at the fitted parameters."""
    from shared_case import mdh_fk
    q = case["q_train"]
    robot = _Robot(build_model(case["nominal_mdh"]))
    out = {}
    for lfl in (True, False):
        cfg = base_set(robot, q, lfl)
        Jf = exact_problem(robot, q, cfg)[1](np.zeros(len(cfg["param_name"])))
        out[f"figaroh_{'expert' if lfl else 'base'}"] = (len(cfg["param_name"]), Jf)
    nom = np.vstack([case["nominal_mdh"], [0.0, 0.0, 0.0, 0.0]])
    q7 = np.hstack([q, np.zeros((q.shape[0], 1))])
    free = ([(k, c) for k in range(1, 5) for c in (0, 1)] + [(1, 2), (2, 2), (3, 2), (4, 2)]
            + [(1, 3), (4, 3), (5, 3), (6, 1)])  # 15 MDH (links 2..6) + marker x

    def model(x):
        m = nom.copy()
        for (k, c), v in zip(free, x[:16], strict=True):
            m[k, c] += v
        w = x[16:19]
        R = pin.exp3(w)
        return ((mdh_fk(m, q7) @ R.T) + x[19:22]).T.reshape(-1) / 1000.0  # figaroh's order, m

    Jm = np.empty((3 * q.shape[0], 22))
    for i in range(22):
        e = np.zeros(22)
        e[i] = 1e-4
        Jm[:, i] = (model(e) - model(-e)) / 2e-4

    def rank(*Ms):
        M = np.hstack([m / np.linalg.norm(m, axis=0) for m in Ms])
        s = np.linalg.svd(M, compute_uv=False)
        return int(np.sum(s > 1e-6 * s[0]))

    res = {"mdh_world_marker": rank(Jm)}
    for nm, (n, Jf) in out.items():
        res[nm] = {"n": n, "rank": rank(Jf), "rank_with_mdh_world_marker": rank(Jf, Jm)}
    cfg, fit = calibrate_exact(robot, q, case["p_train"] / 1000.0, True)
    x = fit.x
    J = exact_problem(robot, q, cfg)[1](x)
    Jn = np.empty_like(J)
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = 1e-6
        Jn[:, i] = (calc_updated_fkm(robot.model, robot.data, x + e, q, cfg)
                    - calc_updated_fkm(robot.model, robot.data, x - e, q, cfg)) / 2e-6
    res["jacobian_vs_fd_max_rel"] = float(np.max(np.abs(J - Jn)) / np.max(np.abs(J)))
    # an arbitrary measurement frame: the noise-free points moved 3.7 deg / 175 mm
    R, t = pin.exp3(np.radians([2.0, -1.0, 3.0])), np.array([150.0, -80.0, 40.0])
    moved = (case["p_train_true"] @ R.T + t) / 1000.0
    for lfl in (False, True):
        fit = calibrate_exact(robot, q, moved, lfl)[1]
        res[f"moved_frame_rms_mm_{'expert' if lfl else 'base'}"] = \
            float(1000.0 * np.sqrt(2.0 * fit.cost / q.shape[0]))
    fit = calibrate_exact(robot, q, case["p_train_true"] / 1000.0, True)[1]
    res["noise_free_rms_mm_expert"] = float(1000.0 * np.sqrt(2.0 * fit.cost / q.shape[0]))
    return res


def predict(robot: _Robot, cfg: dict, x: np.ndarray, q: np.ndarray) -> np.ndarray:
    c = dict(cfg, NbSample=q.shape[0])
    return 1000.0 * calc_updated_fkm(robot.model, robot.data, x, q, c).reshape(3, -1).T


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--serve", action="store_true")
    ap.add_argument("--once", metavar="CONFIG", help="one calibration of CONFIG, as a whole "
                    "process would run it (compare.py's whole-process rows), then exit")
    ap.add_argument("--rank", action="store_true", help="print the span check and exit")
    args = ap.parse_args()
    case = load_case()
    if args.rank:
        print(span_check(case))
        return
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
    import figaroh
    version = f"figaroh {getattr(figaroh, '__version__', '')}".strip()

    def report(label: str, method: str, told: str, calibrate_fn):
        # truth in figaroh's own parameters: the same configuration on the noise-free points
        cfg_t, res_t = calibrate_fn(case["p_train_true"] / 1000.0)

        def rep(fit):
            cfg, res = fit
            names = list(cfg["param_name"])
            err = None
            if names == list(cfg_t["param_name"]):
                d = res.x - res_t.x
                ang = np.array(["phi" in nm for nm in names])
                err = {"len_max_mm": float(np.max(np.abs(d[~ang]))) * 1000.0,
                       "ang_max_deg": float(np.degrees(np.max(np.abs(d[ang]))))}
            return {"tool": f"{version} {label}", "method": method, "told": told,
                    "versions": f"{version}, pinocchio {pin.__version__}",
                    "n_params": len(names), "param_names": names, "nfev": int(res.nfev),
                    "success": bool(res.success), "param_error": err,
                    "p_fit_train": predict(robot, cfg, res.x, q),
                    "p_fit_test": predict(robot, cfg, res.x, qt), "fk_check_mm": fk_dev}
        return rep

    def expert(pm):
        return calibrate_exact(robot, q, pm, like_for_like=True)

    qr_done: dict = {}  # the base set, made by the first (warm-up, untimed) call

    def expert_qr_outside(pm):
        if "cfg" not in qr_done:
            qr_done["cfg"] = base_set(robot, q, True)
        return calibrate_exact(robot, q, pm, like_for_like=True, cfg=dict(qr_done["cfg"]))

    def expert_marker_given(pm):
        return calibrate_exact(robot, q, pm, like_for_like=False)

    def example(pm):
        return calibrate(robot, q, pm, like_for_like=False)

    configs = {
        "expert": (lambda: expert(p), report(
            "expert", "QR base set less the 2 parallel-axis tilts, + marker x (pEEx_1): "
            "planecal's parameter set; lm, exact Jacobian (Pinocchio frame kinematic "
            "regressor)", "-", expert)),
        "expert-qr-outside": (lambda: expert_qr_outside(p), report(
            "expert, QR outside the timing", "as expert; figaroh's QR base-parameter step "
            "(calculate_base_kinematics_regressor: robot and poses only) computed once "
            "beforehand and not timed", "-", expert_qr_outside)),
        "expert-marker-given": (lambda: expert_marker_given(p), report(
            "expert, marker given", "QR base set (incl. 2 parallel-axis tilts), lm, exact "
            "Jacobian (Pinocchio frame kinematic regressor)", "marker", expert_marker_given)),
        "example": (lambda: example(p), report(
            "example, marker given", "QR base set, least_squares lm, FD on calc_updated_fkm",
            "marker", example)),
    }
    serve(configs, None if args.serve else args.repeat, once=args.once)


if __name__ == "__main__":
    main()
