"""Shared open-loop case side by side: planecal (in-process) and the peers (.venv-peers).

    python benchmarks/compare.py [--rounds 5] [--inner 5] [--peers-python .venv-peers/bin/python]

Writes the shared data file if missing (``shared_case.DATA_FILE``). Each peer script runs as
a server in its own process with the peers' interpreter (same data file; planecal never
imports a peer), in three configurations each: ``expert``, like for like (a knowledgeable
user with planecal's information: the measurement frame and the marker's offset from axis 6
estimated, planecal's 22 parameters; the targets are judged against it), the same user told
what planecal estimates (``expert-world-given``, ``expert-marker-given``; for information),
and ``example`` (as the peer's own example/calibration class runs it). Everything is warmed
up once, then timed interleaved over ``rounds`` rounds: per round every planecal row
(``PLANECAL_CONFIGS``: NLS at its default xtol and at the peers' stopping rule, ILM)
``inner`` times each (in this process), then one run of every peer configuration. The load
average is read before every round. One table: what the configuration is told that planecal
estimates, median time, IQR, the range of the per-round medians, ratio to planecal NLS, RMS
residual of the 700 calibration points, tip error of the fitted model against the true
robot on the 300 test poses (each tool's predicted marker positions in the measurement frame
as its fit places it; ``shared_case.point_metrics``), and parameter error.
"""

from __future__ import annotations

import os

# One BLAS thread: on a shared 2-core machine OpenBLAS threads spin against other
# processes and make a (1000 x 23) lstsq 15-60x slower (see benchmarks/README.md).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import shared_case as sc  # noqa: E402
from scale import user_env  # noqa: E402  (benchmarks/scale.py: timed children run as a user's shell)

from planecal.core.model import Model  # noqa: E402
from planecal.core.problem import PointProblem  # noqa: E402
from planecal.identification.points import identify_points  # noqa: E402

TIP_RTOL = 1e-3
"""'Equal' tip error in the targets: within 0.1 % (fits of one parameter set by different
tools agree to ~1e-6 relative; one parameter more or fewer moves it by several %)."""

TARGETS = (("pybotics_case.py", "expert", 300.0), ("figaroh_case.py", "expert", 20.0),
           ("figaroh_case.py", "expert-qr-outside", 20.0))
"""Issue 15: planecal NLS ahead of each peer's like-for-like ``expert`` configuration; issue
25: also of figaroh's with its base-parameter QR step outside the timing."""
WHOLE_TARGET = 3.0
"""Issue 25: planecal ahead of each peer by this factor as whole processes (one command or
script each: interpreter start, imports, reading the case, one fit)."""
WHOLE_PEER_CONFIG = "expert"

PLANECAL_FIXED = ("gamma6", "d3", "d4", "a5", "alpha5")
"""Held at nominal: gamma6 (marker on axis 6), d3, d4 (parallel axes 2-4: only the sum of
the d is determined), a5, alpha5 (with the marker on axis 6, the wrist point has 3 DOF)."""


def mdh_to_model(mdh: np.ndarray, name: str = "ur10-mdh") -> Model:
    """planecal Model (all rows 'dh') of an MDH chain, exactly the same kinematics.

    MDH link k is Rx(alpha_k) Tx(a_k) Rz(theta_k + q_k) Tz(d_k); regrouped, planecal row j
    (j = 1..n) is Rz(q_j + theta_{j-1}) Tz(d_{j-1}) Tx(a_j) Rx(alpha_j) with the MDH values
    of links j-1 and j (0-based), row 0 = Tx(a_0) Rx(alpha_0), and row n has a = alpha = 0.
    """
    mdh = np.asarray(mdh, dtype=float)
    n = mdh.shape[0]
    P = np.zeros((n + 1, 5))
    P[0, 2], P[0, 3] = mdh[0, 1], mdh[0, 0]
    for j in range(1, n + 1):
        P[j, 0], P[j, 1] = mdh[j - 1, 2], mdh[j - 1, 3]
        if j < n:
            P[j, 2], P[j, 3] = mdh[j, 1], mdh[j, 0]
    return Model(name=name, params=P, conventions=("dh",) * (n + 1))


def planecal_problem(case: dict, points: np.ndarray | None = None) -> PointProblem:
    return PointProblem(model=mdh_to_model(case["nominal_mdh"]), theta=case["q_train"],
                        points=case["p_train"] if points is None else points,
                        fixed=PLANECAL_FIXED, point_sigma=case["noise_mm"],
                        test_theta=case["q_test"], test_points=case["p_test_true"])


def _robot_vector(cal) -> np.ndarray:
    return np.array([cal.values[nm] for nm in cal.free if not nm.endswith("0")
                     and nm != "gamma1"]), [nm for nm in cal.free if not nm.endswith("0")
                                            and nm != "gamma1"]


PEERS_XTOL = 1e-8
"""scipy ``least_squares``' default ``xtol``, the stopping rule both peers run with (planecal's
own default is 1e-10: one more Gauss-Newton step on this case)."""

PLANECAL_CONFIGS = {"planecal NLS": ("nls", 1e-10),
                    f"planecal NLS, xtol {PEERS_XTOL:g}": ("nls", PEERS_XTOL),
                    "planecal ILM": ("ilm", 1e-10)}
"""Timed planecal rows: method and step tolerance. "planecal NLS" is planecal's default;
the xtol row stops by the peers' rule (the issue: the same stopping rule where the tools
allow), and the targets are judged on it."""


def time_planecal(pb: PointProblem, method: str, inner: int, xtol: float = 1e-10) -> list[float]:
    times = []
    for _ in range(inner):
        t = time.perf_counter()
        identify_points(pb, method=method, xtol=xtol)
        times.append(time.perf_counter() - t)
    return times


def run_planecal(case: dict, method: str, repeat: int = 0, xtol: float = 1e-10,
                 label: str | None = None) -> dict:
    pb = planecal_problem(case)
    cal = identify_points(pb, method=method, xtol=xtol)
    times = time_planecal(pb, method, repeat, xtol)
    # truth in planecal's own parameters: the same fit on the noise-free points
    exact = identify_points(planecal_problem(case, case["p_train_true"]), method="nls")
    v, names = _robot_vector(cal)
    vt, _ = _robot_vector(exact)
    d = v - vt
    ln = np.array([nm.startswith(("d", "a")) and not nm.startswith("alpha") for nm in names])
    # the instrument frame by its pose (its own parameters are coordinates in a working
    # frame): translation and the small rotation between the fit and the truth
    T_err = cal.instrument_from_base[:3, 3] - exact.instrument_from_base[:3, 3]
    R = cal.instrument_from_base[:3, :3] @ exact.instrument_from_base[:3, :3].T
    w_err = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    pred_train = cal.residuals_after + case["p_train"]
    pred_test = cal.residuals_test + case["p_test_true"]
    return {"tool": label or f"planecal {method.upper()}", "told": "-",
            "method": f"Gauss-Newton, analytic Jacobian, {len(cal.free)} params "
                      f"(16 robot incl. marker a6 + 6 instrument frame), xtol {xtol:g}",
            "n_params": len(cal.free), "times_s": times, "iterations": cal.iterations,
            "param_error": {"len_max_mm": float(max(np.max(np.abs(d[ln])),
                                                    np.max(np.abs(T_err)))),
                            "ang_max_deg": float(np.degrees(max(np.max(np.abs(d[~ln])),
                                                                np.max(np.abs(w_err)))))},
            "p_fit_train": pred_train, "p_fit_test": pred_test}


def kernel() -> str:
    """Name of planecal's kinematics kernel (``core.kinematics.kernel_name``, if any)."""
    try:
        from planecal.core.kinematics import kernel_name
    except ImportError:
        return "numpy"
    return str(kernel_name() if callable(kernel_name) else kernel_name)


class Peer:
    """A peer script running as a server (``peers/_common.serve``) in the peers' venv."""

    def __init__(self, script: str, python: str):
        self.script = script
        self.error: str | None = None
        self.configs: list[str] = []
        try:
            self.proc = subprocess.Popen(
                [python, str(HERE / "peers" / script), "--serve"], stdin=subprocess.PIPE,
                stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
            self.configs = self._read()["ready"]
        except (OSError, ValueError, KeyError) as err:
            self.error = f"{type(err).__name__}: {err}"[:120]
            self.proc = None

    def _read(self) -> dict:
        line = self.proc.stdout.readline()
        if not line:
            raise ValueError(f"{self.script} exited (rc {self.proc.poll()})")
        return json.loads(line)

    def ask(self, cmd: str) -> dict:
        self.proc.stdin.write(cmd + "\n")
        self.proc.stdin.flush()
        return self._read()

    def close(self) -> None:
        if self.proc is not None:
            with contextlib.suppress(OSError, ValueError):
                self.proc.stdin.write("quit\n")
                self.proc.stdin.close()
            self.proc.wait(timeout=60)


def planecal_files(case: dict) -> tuple[Path, Path]:
    """The shared case as a planecal user holds it: the MDH model as an identification model
    YAML and the 700 calibration poses as a touch CSV (q1..q6 deg, x, y, z mm)."""
    from planecal.core.problem import Touches
    from planecal.data.io import save_model, write_touches

    model = sc.DATA_FILE.with_name("ur10_model.yaml")
    data = sc.DATA_FILE.with_name("ur10_points.csv")
    if not model.exists() or model.stat().st_mtime < sc.DATA_FILE.stat().st_mtime:
        save_model(model, mdh_to_model(case["nominal_mdh"]), header="benchmarks shared case")
        write_touches(data, Touches(theta=case["q_train"], points=case["p_train"]))
    return model, data


def whole_process(case: dict, peers_python: str, rounds: int, peers: bool) -> list[str]:
    """Each tool as one process (``planecal calibrate`` on the case's files; each peer script
    with ``--once expert``), interleaved over ``rounds`` rounds; wall and CPU of the child
    (``os.wait4``). The load average before every round."""
    import os as _os

    model, data = planecal_files(case)
    out_json = sc.DATA_FILE.with_name("whole_R.json")
    cmds = {"planecal calibrate (NLS)": [
        str(Path(sys.executable).with_name("planecal")), "calibrate", "--robot", str(model),
        "--data", str(data), "--fix", ",".join(PLANECAL_FIXED), "--point-noise-mm",
        str(case["noise_mm"]), "--out", str(out_json), "--quiet"]}
    if peers:
        for script in ("pybotics_case.py", "figaroh_case.py"):
            cmds[f"{script.split('_')[0]} {WHOLE_PEER_CONFIG} (script)"] = [
                peers_python, str(HERE / "peers" / script), "--once", WHOLE_PEER_CONFIG]
    wall: dict[str, list[float]] = {k: [] for k in cmds}
    cpu: dict[str, list[float]] = {k: [] for k in cmds}
    fails: dict[str, str] = {}
    loads = []
    for _ in range(rounds):
        loads.append(loadavg())
        for k, argv in cmds.items():
            t = time.perf_counter()
            try:
                proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, env=user_env())
            except OSError as err:
                fails[k] = str(err)
                continue
            _, status, usage = _os.wait4(proc.pid, 0)
            if _os.waitstatus_to_exitcode(status) != 0:
                fails[k] = f"exit {_os.waitstatus_to_exitcode(status)}"
            wall[k].append(time.perf_counter() - t)
            cpu[k].append(usage.ru_utime + usage.ru_stime)
    lines = [f"whole process: one command or script per tool (interpreter, imports, the case "
             f"read from its files, one fit), {rounds} interleaved rounds; load average per "
             f"round: {'; '.join(loads)}",
             f"{'process':34}{'wall median':>12}{'wall range':>20}{'cpu median':>12}"
             f"{'cpu range':>20}{'x planecal (cpu)':>18}"]
    base = "planecal calibrate (NLS)"
    c0 = float(np.median(cpu[base])) if cpu[base] else np.nan
    for k in cmds:
        if k in fails or not wall[k]:
            lines.append(f"{k:34}  failed: {fails.get(k, 'no run')}")
            continue
        w, c = np.asarray(wall[k]), np.asarray(cpu[k])
        lines.append(f"{k:34}{_fmt(float(np.median(w))):>12}"
                     f"{_fmt(w.min()) + '-' + _fmt(w.max()):>20}{_fmt(float(np.median(c))):>12}"
                     f"{_fmt(c.min()) + '-' + _fmt(c.max()):>20}{np.median(c) / c0:>18.2f}")
    for k in cmds:
        if k == base or k in fails or not cpu[k]:
            continue
        lead_c = float(np.median(cpu[k])) / c0
        lead_w = float(np.median(wall[k])) / float(np.median(wall[base]))
        lines.append(f"target: planecal ahead of {k} as whole processes by >= "
                     f"x{WHOLE_TARGET:g}: x{lead_c:.2f} CPU, x{lead_w:.2f} wall -> "
                     f"{'met' if min(lead_c, lead_w) >= WHOLE_TARGET else 'MISSED'}")
    return lines


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds")
    ap.add_argument("--inner", type=int, default=5, help="planecal timed runs per round")
    ap.add_argument("--peers-python", default=str(HERE.parent / ".venv-peers" / "bin" / "python"))
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument("--whole-rounds", type=int, default=5,
                    help="interleaved rounds of the whole-process comparison (0: skip it)")
    args = ap.parse_args(argv)
    if not sc.DATA_FILE.exists():
        sc.write_case()
    case = sc.load_case()
    from run import machine
    print(f"machine: {machine()}")
    print(f"kernel: {kernel()}")
    print(f"date: {time.strftime('%Y-%m-%d %H:%M:%S')}; load average at start {loadavg()}")
    peers = [] if args.no_peers else [Peer(s, args.peers_python)
                                      for s in ("pybotics_case.py", "figaroh_case.py")]
    rows = {k: run_planecal(case, m, xtol=x, label=k)  # fit, metrics, warm-up
            for k, (m, x) in PLANECAL_CONFIGS.items()}
    problem = planecal_problem(case)
    times: dict[str, list[float]] = {k: [] for k in PLANECAL_CONFIGS}
    per_round: dict[str, list[float]] = {k: [] for k in times}
    for p in peers:
        for c in p.configs:
            p.ask(f"run {c}")  # warm-up
            times[f"{p.script}:{c}"], per_round[f"{p.script}:{c}"] = [], []
    loads = []
    for r in range(args.rounds):
        loads.append(loadavg())
        for k, (m, x) in PLANECAL_CONFIGS.items():
            t = time_planecal(problem, m, args.inner, x)
            times[k] += t
            per_round[k].append(float(np.median(t)))
        for p in peers:
            for c in p.configs:
                t = p.ask(f"run {c}")["t"]
                times[f"{p.script}:{c}"].append(t)
                per_round[f"{p.script}:{c}"].append(t)
        print(f"round {r + 1}/{args.rounds}: load average {loads[-1]}", flush=True)
    table = []
    for k in PLANECAL_CONFIGS:
        table.append((k, rows[k]))
    for p in peers:
        if p.error:
            table.append((p.script, {"tool": p.script.split("_")[0], "error": p.error}))
        for c in p.configs:
            table.append((f"{p.script}:{c}", p.ask(f"result {c}")))
        p.close()
    print(f"shared case: {sc.DATA_FILE.name}, UR10 MDH, 700 calibration + 300 test poses, "
          f"noise {case['noise_mm']} mm per axis; {args.rounds} interleaved rounds "
          f"(planecal {args.inner} runs a round, each peer configuration 1); "
          f"load average at end {loadavg()}")
    hdr = (f"{'tool':38}{'told':>22}{'N':>4}{'median':>10}{'IQR':>19}{'round medians':>19}"
           f"{'x NLS':>8}{'rms mm':>8}{'tip rms':>8}{'tip max':>8}{'param err mm / deg':>20}")
    print(hdr)
    base = float(np.median(times["planecal NLS"]))
    summary = {}
    true = case["true_mdh"]
    for key, r in table:
        if "error" in r:
            print(f"{r['tool']:38}  cannot run this case: {r['error']}")
            continue
        t = np.asarray(times[key], dtype=float)
        med = float(np.median(t))
        q1, q3 = np.percentile(t, [25, 75])
        rm = per_round[key]
        pm = sc.point_metrics(np.asarray(r["p_fit_train"]), case["p_train"],
                              np.asarray(r["p_fit_test"]), case["p_test_true"])
        pe = r.get("param_error") or (sc.param_error(np.asarray(r["fit_mdh"]), true)
                                      if "fit_mdh" in r else None)
        pes = "n/a" if pe is None else f"{pe['len_max_mm']:.3f} / {pe['ang_max_deg']:.4f}"
        summary[key] = (med, pm["tip_rms_mm"], r["tool"], r.get("told", "?"), r["n_params"])
        print(f"{r['tool'][:38]:38}{r.get('told', '?')[:21]:>22}{r['n_params']:>4}"
              f"{_fmt(med):>10}"
              f"{_fmt(q1) + '-' + _fmt(q3):>19}{_fmt(min(rm)) + '-' + _fmt(max(rm)):>19}"
              f"{med / base:>8.1f}{pm['rms_mm']:>8.4f}"
              f"{pm['tip_rms_mm']:>8.4f}{pm['tip_max_mm']:>8.4f}{pes:>20}")
    print("told: what the configuration is given that planecal estimates (world frame: the "
          "measurement frame, 6 DOF; marker: its offset from axis 6); '-': like for like, "
          "planecal's 22 parameters (frame, marker x offset, 15 robot)")
    print("param err: largest error of the estimated parameters (robot, marker, measurement "
          "frame) against the same configuration fitted to the noise-free points (the truth "
          "in the tool's own parameters); pybotics example (24 MDH, not identifiable): the "
          "19 identifiable MDH combinations against the true table (shared_case.py)")
    print(f"load average per round: {'; '.join(loads)}")
    same = f"planecal NLS, xtol {PEERS_XTOL:g}"
    nls_t, nls_tip = summary[same][:2]
    dflt_t = summary["planecal NLS"][0]
    for script, config, need in TARGETS:
        key = f"{script}:{config}"
        if key not in summary:
            continue
        t, tip, tool = summary[key][:3]
        lead = t / nls_t
        ok = lead >= need and nls_tip <= tip * (1 + TIP_RTOL)
        print(f"target: planecal NLS ahead of {tool} (like for like: {summary[key][4]} "
              f"parameters, the same stopping rule xtol {PEERS_XTOL:g}) by >= x{need:.0f} at "
              f"equal or better tip error: x{lead:.0f}, tip rms {nls_tip:.5f} vs {tip:.5f} mm "
              f"-> {'met' if ok else 'MISSED'} (at planecal's default xtol 1e-10: "
              f"x{t / dflt_t:.0f})")
    for key, (t, tip, tool, told, n) in summary.items():
        if key.startswith("planecal") or key.endswith((":expert", ":expert-qr-outside")):
            continue
        print(f"info: planecal NLS (xtol {PEERS_XTOL:g}) vs {tool} ({n} parameters; told: "
              f"{told}): x{t / nls_t:.0f}, tip rms {nls_tip:.5f} vs {tip:.5f} mm "
              f"({100 * (nls_tip / tip - 1):+.1f} %)")
    if args.whole_rounds:
        print("\n".join(whole_process(case, args.peers_python, args.whole_rounds,
                                      not args.no_peers)))
    return 0


def _fmt(s: float) -> str:
    return "nan" if not np.isfinite(s) else (f"{1e3 * s:.1f} ms" if s < 1 else f"{s:.2f} s")


if __name__ == "__main__":
    sys.exit(main())
