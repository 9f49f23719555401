"""Scale (issue 25, issue 26 "Resources"): the speed-ups change no decision and no number.

- The guard's folds start at the full fit's solution (warm starts): the held-out RMS and
  the verdict are those of the cold folds to ~1e-8 relative, in fewer steps.
- The fast CSV path (``np.loadtxt``) reads exactly what the row-by-row path reads, and
  leaves every malformed file to it (one FILE:LINE error).
- RESULT.json summarises per-touch lists above ``PER_TOUCH_LIST_MAX``; ``--residuals-out``
  has the full table.
- The plausibility scale check and crosscheck compare a bounded number of pairs.
- ``calibrate`` at 1e5 touches runs under an address-space limit with no traceback (slow;
  a reduced run by default).
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from planecal.core.problem import Touches
from planecal.data import io as pio
from planecal.data.describesim import ErrorStd, perturb, robot_side, simulate_description
from planecal.data.planespec import parse_plane_option
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.identification import crossval
from planecal.identification.crosscheck import PAIR_SAMPLE_MAX, pair_distances, pair_sample
from planecal.identification.pipeline import calibrate
from planecal.identification.stages import CalibrationOptions, fit_touches
from planecal.output.report import PER_TOUCH_LIST_MAX, per_touch_table, run_result_dict

REL = 1e-8


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= REL * max(abs(a), abs(b))


@pytest.fixture(scope="module")
def puma_touches():
    nominal = pio.load_model("puma560")
    true = true_robot(nominal, "table3")
    plan = TouchPlan(grid=(0, 0), random=300, plane_noise_mm=(0.25, 0.25, 0.25),
                     joint_noise_rad=1e-4)
    sim = simulate(true, plan, np.random.default_rng(5))
    return nominal, Touches(theta=sim.theta_read, source="sim.csv")


@pytest.fixture(scope="module")
def ur5_touches():
    nominal = pio.load_robot("ur5")
    rng = np.random.default_rng(2)
    true = perturb(nominal, ErrorStd(), rng)
    planes = [parse_plane_option("table: z = 100"), parse_plane_option("wall: x = 450")]
    sides = tuple(robot_side(nominal, p, 45.0, rng) for p in planes)
    sim = simulate_description(true, sides, rng, random=80, plane_noise_mm=(0.05,) * 3)
    return nominal, Touches(theta=sim.theta_read, plane=sim.plane, source="ur5.csv")


def _guard_both(robot, touches, options):
    main = fit_touches(robot, touches, options)
    warm = (main.problem.names, main.problem.solution_phi(main.calibration.values))
    opts = CalibrationOptions(**{**options.__dict__, "fixed": main.problem.fixed})
    cold_v, _ = crossval.guard(robot, touches, opts)
    warm_v, _ = crossval.guard(robot, touches, opts, warm=warm)
    return cold_v, warm_v


@pytest.mark.parametrize("method", ["nls", "ilm"])
def test_warm_folds_give_the_cold_folds_numbers_identification_model(puma_touches, method):
    robot, touches = puma_touches
    opts = CalibrationOptions(method=method, fixed=("a2",), plane_sigma=0.25,
                              joint_sigma=np.full(6, 1e-4) if method == "ilm" else None)
    cold, warm = _guard_both(robot, touches, opts)
    assert cold.action == warm.action
    assert _close(cold.nominal_rms, warm.nominal_rms)
    assert _close(cold.calibrated_rms, warm.calibrated_rms)


def test_warm_folds_give_the_cold_folds_numbers_description_map(ur5_touches):
    robot, touches = ur5_touches
    cold, warm = _guard_both(robot, touches, CalibrationOptions())  # map, sigma estimated
    assert cold.action == warm.action
    assert _close(cold.nominal_rms, warm.nominal_rms)
    assert _close(cold.calibrated_rms, warm.calibrated_rms)


def test_warm_folds_take_fewer_steps(puma_touches, monkeypatch):
    robot, touches = puma_touches
    import planecal.identification.identify as ident

    steps: list[int] = []
    real = ident.solve

    def counting(pb, **kw):
        sol = real(pb, **kw)
        steps.append(sol.iterations)
        return sol

    monkeypatch.setattr(ident, "solve", counting)
    opts = CalibrationOptions(method="nls", fixed=("a2",), plane_sigma=0.25)
    main = fit_touches(robot, touches, opts)
    warm = (main.problem.names, main.problem.solution_phi(main.calibration.values))
    rng = np.random.default_rng(0)
    steps.clear()
    crossval.kfold_heldout(robot, touches, opts, 5, rng)
    cold_steps = sum(steps)
    steps.clear()
    crossval.kfold_heldout(robot, touches, opts, 5, np.random.default_rng(0), warm)
    assert sum(steps) < cold_steps


# ---------------------------------------------------------------------------------------
# the CSV fast path
# ---------------------------------------------------------------------------------------
def _exact(path: Path, n_joints: int | None, monkeypatch) -> Touches | str:
    monkeypatch.setattr(pio, "_read_touches_fast", lambda *a: None)
    try:
        return pio.read_touches(path, n_joints)
    except Exception as err:  # the error text is compared
        return str(err)
    finally:
        monkeypatch.undo()


GOOD = [
    "# c\nq1,q2\n1.5,2\n-3e1,4.25\n",
    "q1,q2,plane\n1,2,floor\n3,4, wall \n5,6,floor",
    "\ufeffpose,q2,q1\nA,1,2\nB,3,4\n",
    "q1,q2,x,y,z\n1,2,3,4,5\n6,7,8,9,10\n",
    "q1,q2\r\n1,2\r\n3,4\r\n",
    "\n\n# top\n  q1 , q2  \n 1.25 , 2 \n",
]
BAD = [
    "q1,q2\n1,2\n\n3,4\n",  # a blank line: the exact path (it is fine there too)
    "q1,q2\n1,2\n# mid\n3,4\n",  # a comment between rows
    "q1,q2\n1,nan\n",
    "q1,q2\n1,2,3\n",
    "q1,q2\n1\n",
    "q1,q2\n1_0,2\n",
    "q1,q2\n1e6,2\n",
    "q1,q2\n1,2#x\n",
    "q1,q3\n1,2\n",
    "q1,q2,plane\n1,2,floor\n" + "3,4," + "w" * 300 + "\n",
    "q1,q2\n",
    "",
]


@pytest.mark.parametrize("text", GOOD + BAD)
def test_fast_csv_path_reads_what_the_exact_path_reads(tmp_path, monkeypatch, text):
    path = tmp_path / "t.csv"
    path.write_text(text, newline="")
    exact = _exact(path, None, monkeypatch)
    try:
        got: Touches | str = pio.read_touches(path)
    except Exception as err:
        got = str(err)
    if isinstance(exact, str):
        assert got == exact  # the same one-line error (the fast path declined)
        return
    assert isinstance(got, Touches)
    assert np.array_equal(got.theta, exact.theta)
    assert (got.plane, got.pose, got.lines, got.source) == (exact.plane, exact.pose,
                                                            exact.lines, exact.source)
    assert (got.points is None) == (exact.points is None)
    if got.points is not None:
        assert np.array_equal(got.points, exact.points)


@pytest.mark.parametrize("text", GOOD + BAD + [
    "q1,q2\n+1.5,2\n",  # what one C parser takes and the other may not: the same values
    "q1,q2\n.5,5.\n",
    "q1,q2\n1E2,-0\n",
    "q1,q2\n0x10,2\n",
    "q1,q2\ninf,2\n",
    "q1,q2\n1,\n",
    "q1,q2,plane\n1,2,\n",
    'q1,q2,plane\n1,2,"a,b"\n',
    "q1,q2,plane\n1,2,fl\x01oor\n",
    "q1,q2,plane\n1,2,b\n3,4,a\n5,6,b\n",
])
def test_arrow_csv_path_reads_what_the_exact_path_reads(tmp_path, monkeypatch, text):
    pytest.importorskip("pyarrow", reason="pyarrow (the fast extra) is not installed")
    path = tmp_path / "t.csv"
    path.write_text(text, newline="")
    exact = _exact(path, None, monkeypatch)
    monkeypatch.setattr(pio, "ARROW_BYTES", 0)  # every body through pyarrow
    monkeypatch.setattr(pio, "_parse_loadtxt", lambda *a: None)  # and no second parser
    try:
        got: Touches | str = pio.read_touches(path)
    except Exception as err:
        got = str(err)
    if isinstance(exact, str):
        assert got == exact
        return
    assert isinstance(got, Touches)
    assert np.array_equal(got.theta, exact.theta)
    assert (got.plane, got.pose, got.lines) == (exact.plane, exact.pose, exact.lines)
    if got.points is not None:
        assert np.array_equal(got.points, exact.points)


def test_arrow_parses_numbers_to_the_nearest_double(monkeypatch):
    """pyarrow's numbers are float()'s, bit for bit, over cells as planecal and users write
    them: 1-17 significant digits, exponents, signs, near-halfway decimals."""
    pytest.importorskip("pyarrow", reason="pyarrow (the fast extra) is not installed")
    rng = np.random.default_rng(5)
    v = np.concatenate([rng.uniform(-400, 400, 4000), rng.normal(0, 1e-3, 2000),
                        10.0 ** rng.uniform(-8, 4.9, 2000) * rng.choice([-1, 1], 2000)]).tolist()
    digits = rng.integers(0, 17, 2000).tolist()
    cells = ([f"{x:.10f}" for x in v[:4000]] + [repr(x) for x in v[4000:6000]]
             + [f"{x:.{d}e}" for x, d in zip(v[6000:], digits, strict=True)]
             + [f"{x:.17g}" for x in v[:2000]])
    cells += [c[:-1] + "5" for c in cells[:3000]]  # decimals ending in 5 (halfway-prone)
    cells = cells[: len(cells) // 2 * 2]
    body = "\n".join(f"{a},{b}" for a, b in zip(cells[::2], cells[1::2], strict=True)) + "\n"
    table = pio._parse_arrow(body, 0, ["q1", "q2"], [])
    assert table is not None and table.rows == len(cells) // 2
    got = np.column_stack([table.numbers["q1"], table.numbers["q2"]]).ravel()
    assert np.array_equal(got, np.array([float(c) for c in cells]))


def test_fast_csv_path_is_taken_for_well_formed_files(tmp_path):
    raw = "q1,q2,plane\n" + "".join(f"{i * 0.123456789:.10f},{-i:.3f},p{i % 3}\n"
                                    for i in range(500))
    fast = pio._read_touches_fast(raw, "x.csv", None)
    assert fast is not None and fast.count == 500 and fast.lines[0] == 2
    assert set(fast.plane) == {"p0", "p1", "p2"}
    assert np.array_equal(fast.theta[:, 0], np.radians([float(f"{i * 0.123456789:.10f}")
                                                        for i in range(500)]))


# ---------------------------------------------------------------------------------------
# RESULT.json above the list limit, the side file, bounded pair counts
# ---------------------------------------------------------------------------------------
def test_result_lists_become_summaries_above_the_limit(puma_touches, tmp_path):
    robot, touches = puma_touches
    run = calibrate(robot, touches, CalibrationOptions(fixed=("a2",), plane_sigma=0.25,
                                                       guard=False))
    full = run_result_dict(run)
    assert full["per_touch"]["listed"] and len(full["residuals_after_mm"]) == touches.count
    small = run_result_dict(run, lists=False)
    assert small["residuals_after_mm"] is None and small["residuals_before_mm"] is None
    s = small["per_touch"]["summaries"]["residuals_after_mm"]
    r = np.asarray(full["residuals_after_mm"])
    assert s["count"] == touches.count and np.isclose(s["rms"], np.sqrt(np.mean(r**2)))
    assert sum(s["histogram"]["counts"]) == touches.count
    assert small["parameters"] == full["parameters"]
    assert len(pio.json_text(small)) < len(pio.json_text(full))
    table = per_touch_table(run)
    assert np.allclose(table["residual_after_mm"], r)
    for name in ("r.csv", "r.npy"):
        pio.write_table(tmp_path / name, table)
    back = np.load(tmp_path / "r.npy", allow_pickle=False)
    assert np.array_equal(back["residual_after_mm"], table["residual_after_mm"])
    lines = (tmp_path / "r.csv").read_text().splitlines()
    assert lines[0].split(",")[:3] == ["touch", "line", "plane"] and len(lines) == 301
    assert PER_TOUCH_LIST_MAX == 20_000


def test_pair_checks_are_bounded_and_exact_below_the_bound():
    from scipy.spatial.distance import pdist

    pts = np.random.default_rng(3).normal(size=(300, 3)) * 500
    assert np.allclose(pair_distances(pts), pdist(pts), rtol=1e-15, atol=0)
    assert pair_sample(300) == slice(None)
    big = pair_sample(10 * PAIR_SAMPLE_MAX)
    assert len(big) == PAIR_SAMPLE_MAX and np.all(np.diff(big) > 0)
    assert np.array_equal(big, pair_sample(10 * PAIR_SAMPLE_MAX))  # repeatable


# ---------------------------------------------------------------------------------------
# calibrate at scale under a memory limit
# ---------------------------------------------------------------------------------------
def _calibrate_limited(tmp_path: Path, count: int, limit_mb: int) -> tuple[int, str, float]:
    """Simulate ``count`` touches (in this process), then run ``planecal calibrate`` in a
    child whose address space is limited to ``limit_mb``; returns (exit code, stderr, the
    child's CPU seconds)."""
    nominal = pio.load_model("puma560")
    true = true_robot(nominal, "table3")
    rng = np.random.default_rng(9)
    base = simulate(true, TouchPlan(grid=(0, 0), random=2000,
                                    plane_noise_mm=(0.25, 0.25, 0.25), joint_noise_rad=1e-4), rng)
    reps = -(-count // 2000)  # tile the simulated readings, each copy jittered (no duplicates)
    theta = np.vstack([base.theta_read + rng.normal(0, 2e-5, base.theta_read.shape)
                       for _ in range(reps)])[:count]
    data = tmp_path / "big.csv"
    pio.write_touches(data, Touches(theta=theta))
    env = {**os.environ, "PLANECAL_KERNEL": "numpy", "PLANECAL_MAX_INPUT_MB": "1000",
           "PLANECAL_MAX_TOUCHES": str(count)}
    code = ("import resource, sys\n"
            f"resource.setrlimit(resource.RLIMIT_AS, ({limit_mb << 20}, {limit_mb << 20}))\n"
            "from planecal.cli import main\n"
            "sys.exit(main(sys.argv[1:]))\n")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run([sys.executable, "-c", code, "calibrate", "--robot", "puma560",
                           "--data", str(data), "--fix", "a2", "--plane-noise-mm", "0.25",
                           "--out", str(tmp_path / "R.json"), "--quiet"],
                          capture_output=True, text=True, env=env, timeout=3600)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return proc.returncode, proc.stderr, cpu


def _check_limited(tmp_path: Path, count: int, limit_mb: int) -> None:
    rc, err, _ = _calibrate_limited(tmp_path, count, limit_mb)
    assert "Traceback" not in err, err[-2000:]
    assert rc == 0, err[-2000:]
    doc = json.loads((tmp_path / "R.json").read_text())
    assert doc["poses"] == count and doc["guard"]["action"] == "kept"
    listed = count <= PER_TOUCH_LIST_MAX
    assert doc["per_touch"]["listed"] is listed
    assert (doc["residuals_after_mm"] is None) is (not listed)


def test_calibrate_25k_touches_under_a_memory_limit(tmp_path):
    """Reduced: 25,000 touches (past the list limit) in 1.5 GB of address space."""
    _check_limited(tmp_path, 25_000, 1536)


@pytest.mark.slow
def test_calibrate_1e5_touches_under_a_memory_limit(tmp_path):
    """1e5 touches (the 37 GB pdist of issue 25 is gone) in 2.5 GB of address space."""
    _check_limited(tmp_path, 100_000, 2560)


@pytest.mark.parametrize("method", ["map", "ilm"])
def test_tall_problem_paths_give_the_same_fit(ur5_touches, puma_touches, monkeypatch, method):
    """Above solver.TALL_ROWS rows the step takes the equilibrated normal equations (or the
    QR-reduced lstsq) and the SVD the CholeskyQR2 factor: the same fit as the small-problem
    paths, to 1e-8 of each value and of its std (lowered here to run them on a small set)."""
    from planecal.core import solver

    if method == "map":
        robot, touches = ur5_touches
        opts = CalibrationOptions()
    else:
        robot, touches = puma_touches
        opts = CalibrationOptions(method="ilm", fixed=("a2",), plane_sigma=0.25,
                                  joint_sigma=np.full(6, 1e-4))
    small = fit_touches(robot, touches, opts).calibration
    monkeypatch.setattr(solver, "TALL_ROWS", 50)
    tall = fit_touches(robot, touches, opts).calibration
    for nm, v in small.values.items():
        assert abs(tall.values[nm] - v) <= 1e-8 * small.std[nm] + 1e-12 * abs(v), nm
        assert tall.std[nm] == pytest.approx(small.std[nm], rel=1e-7), nm
    assert np.allclose(tall.singular_values, small.singular_values, rtol=1e-8)
    assert [d.singular_value for d in tall.error_directions] == pytest.approx(
        [d.singular_value for d in small.error_directions], rel=1e-8)


def test_thinning_and_label_codes():
    """``every_kth`` keeps at most ``most`` rows, evenly strided, all of them when there are
    no more; ``label_codes`` numbers labels in first-seen order."""
    from planecal.core.problem import every_kth, label_codes

    for n, most in ((10, 20), (20, 20), (21, 20), (39, 20), (40, 20), (1_000_001, 20_000)):
        got = every_kth(np.arange(n), most)
        assert got.size <= most and got[0] == 0 and (n <= most) == (got.size == n)
        assert np.all(np.diff(got) == (got[1] - got[0] if got.size > 1 else 1))
    assert every_kth(list(range(5)), 2) == [0, 3]
    unique, code = label_codes(("wall", "table", "wall", " wall", "table"))
    assert unique == ["wall", "table", " wall"] and code.tolist() == [0, 1, 0, 2, 1]
    assert label_codes(())[0] == [] and label_codes(())[1].shape == (0,)
