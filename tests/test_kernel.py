"""The numba kernel of FK + Jacobian against the numpy kernel (the tested fallback that the
rest of the suite runs, see conftest.py), the ``base`` frame on both kernels, and the
kernel choice (``PLANECAL_KERNEL``, ``kernel_name``, ``use_kernel``).

The numba tests skip when numba is not importable (``pip install 'planecal[fast]'``).
"""

from __future__ import annotations

import os
import sys
import threading

import numpy as np
import pytest

import cpubound
from planecal.core import kinematics
from planecal.core.kinematics import (
    KERNEL_ENV,
    kernel_name,
    tip_jacobian,
    tip_jacobian_columns,
    tip_jacobian_z,
    tip_position,
    use_kernel,
)
from planecal.data.io import load_model
from planecal.data.simulate import simulate
from planecal.errors import InputError, PlanecalError
from planecal.identification.identify import identify
from planecal.studies.experiment import paper_setup, split

NOT_INSTALLED = ("PLANECAL_KERNEL=numba but numba is not installed: pip install "
                 "'planecal[fast]' or unset PLANECAL_KERNEL")


def _numba_available() -> bool:
    with use_kernel("numpy"):  # the check itself must not fail when numba is missing
        module, _ = kinematics._numba_kernel()
    return module is not None


@pytest.fixture(scope="module")
def numba_kernel():
    """Skips the test when numba does not import; else numba is loaded (compiled or from
    its cache) before the test times or compares anything."""
    if not _numba_available():
        pytest.skip("numba is not importable (pip install 'planecal[fast]'): the numba "
                    "kernel is not tested")


def _random_robot(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n+1, 5) rows with every parameter nonzero, beta too (Hayati-like rows)."""
    params = np.empty((n + 1, 5))
    params[:, 0] = rng.uniform(-np.pi, np.pi, n + 1)
    params[:, 1:3] = rng.normal(scale=300.0, size=(n + 1, 2))
    params[:, 3:5] = rng.uniform(-np.pi, np.pi, (n + 1, 2))
    return params


def _random_base(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    base = np.eye(4)
    base[:3, :3], base[:3, 3] = q, rng.normal(scale=500.0, size=3)
    return base


def _all(params, theta, base=None):
    """Every output of the three public functions."""
    tj = tip_jacobian(params, theta, base=base)
    tz = tip_jacobian_z(params, theta, base=base)
    return {"tip_position": tip_position(params, theta, base=base), "tip": tj.tip,
            "d_params": tj.d_params, "d_theta": tj.d_theta, "z.tip": tz.tip,
            "z.d_params": tz.d_params, "z.d_theta": tz.d_theta}


def _shapes(m: int, n: int) -> dict[str, tuple[int, ...]]:
    k = 5 * (n + 1)
    return {"tip_position": (m, 3), "tip": (m, 3), "d_params": (m, 3, k), "d_theta": (m, 3, n),
            "z.tip": (m, 3), "z.d_params": (m, 1, k), "z.d_theta": (m, 1, n)}


SIZES = (0, 1, 1023, 1024, 1025, 3000)  # across the numpy path's 1024-pose blocks


@pytest.mark.parametrize("n", range(1, 8))
def test_numba_equals_numpy_on_random_robots(numba_kernel, n):
    rng = np.random.default_rng(100 + n)
    for m in SIZES:
        params = _random_robot(rng, n)
        theta = rng.uniform(-np.pi, np.pi, (m, n))
        for base in (None, _random_base(rng)):
            with use_kernel("numpy"):
                ref = _all(params, theta, base)
            with use_kernel("numba"):
                assert kernel_name() == "numba"
                got = _all(params, theta, base)
            for key, shape in _shapes(m, n).items():
                assert got[key].shape == ref[key].shape == shape, key
                np.testing.assert_allclose(got[key], ref[key], rtol=1e-12, atol=1e-9,
                                           err_msg=f"{key}, n={n}, m={m}, base={base}")


def test_numba_layout_pose_major(numba_kernel):
    rng = np.random.default_rng(1)
    params, theta = _random_robot(rng, 6), rng.uniform(-3, 3, (50, 6))
    with use_kernel("numba"):
        tj = tip_jacobian(params, theta)
        tz = tip_jacobian_z(params, theta)
        tip_cm, jac_cm = kinematics._tip_jacobian_cm(params, theta)
    assert tj.d_params.flags.c_contiguous and tz.d_params.flags.c_contiguous
    assert tj.tip.flags.c_contiguous
    assert np.shares_memory(tj.d_theta, tj.d_params)
    np.testing.assert_array_equal(tj.d_theta, tj.d_params[:, :, 5::5])
    # the component-major contract of _tip_jacobian_cm, as views
    assert tip_cm.shape == (3, 50) and jac_cm.shape == (35, 3, 50)
    np.testing.assert_array_equal(jac_cm.transpose(2, 1, 0), tj.d_params)
    # the z-only kernel gives the z row of the full one, bit for bit
    np.testing.assert_array_equal(tz.d_params, tj.d_params[:, 2:3])
    np.testing.assert_array_equal(tz.d_theta, tj.d_theta[:, 2:3])


def test_numba_accepts_read_only_and_strided_inputs(numba_kernel, puma):
    rng = np.random.default_rng(2)
    theta = np.asfortranarray(rng.uniform(-3, 3, (40, 6)))  # not C-contiguous
    theta_1 = theta[7]  # one pose, (n,)
    assert not puma.params.flags.writeable
    with use_kernel("numpy"):
        ref, ref_1 = tip_jacobian(puma.params, theta), tip_position(puma.params, theta_1)
    with use_kernel("numba"):
        got, got_1 = tip_jacobian(puma.params, theta), tip_position(puma.params, theta_1)
    np.testing.assert_allclose(got.d_params, ref.d_params, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(got_1, ref_1, rtol=1e-12, atol=1e-9)
    assert got_1.shape == (1, 3)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_base_is_the_explicit_transform(kernel, request):
    if kernel == "numba":
        request.getfixturevalue("numba_kernel")
    rng = np.random.default_rng(3)
    params, theta = _random_robot(rng, 6), rng.uniform(-np.pi, np.pi, (1500, 6))
    base = _random_base(rng)
    R, t = base[:3, :3], base[:3, 3]
    with use_kernel(kernel):
        plain = _all(params, theta)
        framed = _all(params, theta, base)
        framed_again = _all(params, theta, base)  # cached work arrays: no state kept
        plain_again = _all(params, theta)
    rot = {"tip_position": plain["tip_position"] @ R.T + t, "tip": plain["tip"] @ R.T + t,
           "d_params": np.einsum("ij,mjk->mik", R, plain["d_params"]),
           "d_theta": np.einsum("ij,mjk->mik", R, plain["d_theta"])}
    rot["z.tip"] = rot["tip"]
    rot["z.d_params"] = rot["d_params"][:, 2:3]
    rot["z.d_theta"] = rot["d_theta"][:, 2:3]
    for key, want in rot.items():
        np.testing.assert_allclose(framed[key], want, rtol=1e-12, atol=1e-9, err_msg=key)
        np.testing.assert_array_equal(framed_again[key], framed[key])
        np.testing.assert_array_equal(plain_again[key], plain[key])
    # the identity is the default, bit for bit
    with use_kernel(kernel):
        ident = _all(params, theta, np.eye(4))
    for key in plain:
        np.testing.assert_array_equal(ident[key], plain[key])


@pytest.mark.parametrize("bad, match", [
    (np.eye(3), r"\(4, 4\) rigid transform, got shape \(3, 3\)"),
    (np.eye(4)[:3], r"got shape \(3, 4\)"),
    (np.diag([2.0, 1.0, 1.0, 1.0]), "rotation"),
    (np.diag([-1.0, 1.0, 1.0, 1.0]), "det"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [1, 0, 0, 1.0]]), "last row"),
    (np.full((4, 4), np.nan), "finite"),
])
def test_bad_base_is_a_clear_value_error(puma, bad, match):
    theta = np.zeros((2, 6))
    for f in (tip_position, tip_jacobian, tip_jacobian_z):
        with pytest.raises(ValueError, match=match):
            f(puma.params, theta, base=bad)


def test_numba_jacobian_matches_central_differences(numba_kernel):
    rng = np.random.default_rng(4)
    params, theta = _random_robot(rng, 6), rng.uniform(-np.pi, np.pi, (5, 6))
    base = _random_base(rng)
    h = 1e-6
    with use_kernel("numba"):
        tj = tip_jacobian(params, theta, base=base)
        flat = params.ravel()
        for k in range(flat.size):
            e = np.zeros_like(flat)
            e[k] = h
            num = (tip_position((flat + e).reshape(params.shape), theta, base=base)
                   - tip_position((flat - e).reshape(params.shape), theta, base=base)) / (2 * h)
            np.testing.assert_allclose(tj.d_params[:, :, k], num, atol=2e-5, rtol=1e-6)
        for k in range(6):
            e = np.zeros_like(theta)
            e[:, k] = h
            num = (tip_position(params, theta + e, base=base)
                   - tip_position(params, theta - e, base=base)) / (2 * h)
            np.testing.assert_allclose(tj.d_theta[:, :, k], num, atol=2e-5, rtol=1e-6)


@pytest.mark.parametrize("kernel", ["numpy", "numba"])
def test_zero_poses(kernel, request, puma):
    if kernel == "numba":
        request.getfixturevalue("numba_kernel")
    with use_kernel(kernel):
        for base in (None, np.eye(4)):
            out = _all(puma.params, np.zeros((0, 6)), base)
            for key, shape in _shapes(0, 6).items():
                assert out[key].shape == shape, key


def test_numba_threads_give_the_serial_numbers(numba_kernel):
    rng = np.random.default_rng(5)
    params = _random_robot(rng, 6)
    thetas = [rng.uniform(-3, 3, (4000, 6)) for _ in range(4)]
    bases = [_random_base(rng) for _ in range(4)]
    with use_kernel("numba"):
        serial = [tip_jacobian(params, th, base=b).d_params for th, b in zip(thetas, bases,
                                                                              strict=True)]
        results: list = [None] * 4

        def work(i: int) -> None:
            for _ in range(3):
                results[i] = tip_jacobian(params, thetas[i], base=bases[i]).d_params

        threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    for got, want in zip(results, serial, strict=True):
        np.testing.assert_array_equal(got, want)


def test_identify_same_with_both_kernels(numba_kernel):
    from planecal.core.problem import PlaneProblem

    nominal = load_model("puma560")
    setup = paper_setup(nominal)
    rng = np.random.default_rng(1)
    with use_kernel("numpy"):
        sim = simulate(setup.true, setup.plan, rng)
    idx, _ = split(sim.theta_read.shape[0], sim.theta_read.shape[0] - 60, rng)
    for method, kw in (("nls", {}), ("ilm", {"joint_sigma": np.full(6, 1e-4)})):
        problem = PlaneProblem(model=nominal, theta=sim.theta_read[idx], fixed=("a2",),
                               plane_sigma=0.25, **kw)
        out = {}
        for kernel in ("numpy", "numba"):
            with use_kernel(kernel):
                out[kernel] = identify(problem, method=method)
        a, b = out["numpy"], out["numba"]
        assert a.free == b.free and a.iterations == b.iterations
        va = np.array([a.values[k] for k in a.free])
        vb = np.array([b.values[k] for k in a.free])
        np.testing.assert_allclose(vb, va, rtol=1e-9, atol=0, err_msg=method)
        sa = np.array([a.std[k] for k in a.free])
        sb = np.array([b.std[k] for k in a.free])
        np.testing.assert_allclose(sb, sa, rtol=1e-9, err_msg=method)
        np.testing.assert_allclose(b.rms_after, a.rms_after, rtol=1e-9)



@pytest.mark.parametrize("kernel", ["numpy_kernel", "numba_kernel"])
def test_columns_are_the_full_jacobians_columns(kernel, request):
    """``tip_jacobian_columns`` is ``tip_jacobian`` with the chosen columns, on each kernel
    (any order, repeats, none), with and without a base; bad columns are a ValueError."""
    request.getfixturevalue(kernel)
    name = kernel.split("_")[0]
    rng = np.random.default_rng(7)
    for n in (1, 3, 6):
        params = _random_robot(rng, n)
        for m in (0, 1, 700, 1025):
            theta = rng.uniform(-np.pi, np.pi, (m, n))
            for base in (None, _random_base(rng)):
                for cols in (np.arange(5 * (n + 1)), rng.permutation(5 * (n + 1))[:n + 2],
                             np.array([4, 4, 0]), np.array([], dtype=int)):
                    with use_kernel(name):
                        full = tip_jacobian(params, theta, base=base)
                        got = tip_jacobian_columns(params, theta, cols, base=base)
                    assert got.d_params.shape == (m, 3, cols.size)
                    np.testing.assert_allclose(got.d_params, full.d_params[:, :, cols],
                                               rtol=1e-13, atol=1e-10)
                    np.testing.assert_allclose(got.d_theta, full.d_theta, rtol=1e-13,
                                               atol=1e-10)
                    np.testing.assert_allclose(got.tip, full.tip, rtol=1e-13, atol=1e-10)
    with pytest.raises(ValueError, match="columns must lie"):
        tip_jacobian_columns(params, theta, [5 * (n + 1)])


@pytest.fixture
def numpy_kernel():
    """The numpy kernel (always there)."""


def test_point_calibration_same_with_both_kernels(numba_kernel):
    """The open-loop point fit (free columns only, chain started at the instrument frame)
    gives the same calibration on both kernels."""
    from planecal.core.problem import PointProblem
    from planecal.data.pointsim import simulate_points, workspace_poses
    from planecal.identification.points import identify_points

    nominal = load_model("puma560")
    setup = paper_setup(nominal)
    rng = np.random.default_rng(3)
    with use_kernel("numpy"):
        sim = simulate_points(setup.true, workspace_poses(setup.true, 80, rng), rng,
                              noise_mm=0.05)
    problem = PointProblem(model=nominal, theta=sim.theta_read, points=sim.points,
                           point_sigma=0.05)
    out = {}
    for kernel in ("numpy", "numba"):
        with use_kernel(kernel):
            out[kernel] = identify_points(problem)
    a, b = out["numpy"], out["numba"]
    assert a.free == b.free and a.iterations == b.iterations
    for key in a.free:
        assert abs(b.values[key] - a.values[key]) <= 1e-9 * a.std[key], key
        assert b.std[key] == pytest.approx(a.std[key], rel=1e-9), key
    assert b.chi2 == pytest.approx(a.chi2, rel=1e-9)


# -- the choice of kernel ------------------------------------------------------------------

@pytest.mark.parametrize("value, want", [
    (None, "auto"), ("", "auto"), ("auto", "auto"), (" AUTO ", "auto"), ("numpy", "numpy"),
    ("NumPy", "numpy"), ("numba", "numba"), (" numba\n", "numba"),
])
def test_kernel_values(value, want):
    assert kinematics._requested_kernel(value) == want


@pytest.mark.parametrize("value", ["fast", "numpy,numba", "1", "jax"])
def test_bad_kernel_value_is_one_clear_error(value, monkeypatch, puma):
    with pytest.raises(InputError, match="is not a kernel: use auto, numpy or numba") as e:
        kinematics._requested_kernel(value)
    assert "\n" not in str(e.value)
    monkeypatch.setenv(KERNEL_ENV, value)
    with pytest.raises(PlanecalError, match=f"PLANECAL_KERNEL={value!r} is not a kernel"):
        tip_position(puma.params, np.zeros((1, 6)))
    with pytest.raises(InputError):
        kernel_name()
    with pytest.raises(InputError), use_kernel(value):
        pass
    assert os.environ[KERNEL_ENV] == value


def test_explicit_numba_without_numba_is_one_clear_error(monkeypatch, puma):
    # as _numba_kernel() records it when numba is not installed
    monkeypatch.setattr(kinematics, "_NUMBA", [(None, kinematics._NOT_INSTALLED)])
    assert kinematics._NOT_INSTALLED == NOT_INSTALLED
    monkeypatch.setenv(KERNEL_ENV, "numba")
    with pytest.raises(InputError) as e:
        tip_jacobian(puma.params, np.zeros((1, 6)))
    assert str(e.value) == NOT_INSTALLED
    monkeypatch.setenv(KERNEL_ENV, "auto")  # auto falls back to numpy
    assert kernel_name() == "numpy"
    assert tip_jacobian(puma.params, np.zeros((1, 6))).d_params.shape == (1, 3, 35)
    with pytest.raises(InputError, match="numba is not installed"), use_kernel("numba"):
        pass
    assert os.environ[KERNEL_ENV] == "auto"


def test_use_kernel_restores_the_environment(monkeypatch):
    monkeypatch.delenv(KERNEL_ENV, raising=False)
    with use_kernel("numpy"):
        assert os.environ[KERNEL_ENV] == "numpy" and kernel_name() == "numpy"
    assert KERNEL_ENV not in os.environ
    monkeypatch.setenv(KERNEL_ENV, "auto")
    with pytest.raises(RuntimeError), use_kernel("numpy"):
        raise RuntimeError
    assert os.environ[KERNEL_ENV] == "auto"


def _python(code: str, kernel: str | None, **env: str) -> cpubound.Completed:
    environ = {k: v for k, v in os.environ.items() if k != KERNEL_ENV} | env
    if kernel is not None:
        environ[KERNEL_ENV] = kernel
    return cpubound.run([sys.executable, "-W", "error", "-c", code], env=environ, text=True,
                        cpu_limit=120)


NO_NUMBA = "import sys; sys.modules['numba'] = None\n"  # as if numba were not installed
# one process, every value of PLANECAL_KERNEL in turn (it is read at every call): prints the
# kernel that ran, or the error
CALLS = """
import os
import numpy as np
from planecal.core.kinematics import kernel_name, tip_jacobian
from planecal.errors import InputError
for value in (None, "auto", "numpy", "numba", "NumPy"):
    if value is None:
        os.environ.pop("PLANECAL_KERNEL", None)
    else:
        os.environ["PLANECAL_KERNEL"] = value
    try:
        tip_jacobian(np.zeros((7, 5)), np.zeros((3, 6)))
        print(value, kernel_name())
    except InputError as exc:
        print(value, "error:", exc)
"""


def _kernels_run(stdout: str) -> dict[str, str]:
    return dict(line.split(" ", 1) for line in stdout.splitlines())


def test_environment_variable_without_numba():
    r = _python(NO_NUMBA + CALLS, None)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert _kernels_run(r.stdout) == {"None": "numpy", "auto": "numpy", "numpy": "numpy",
                                      "numba": f"error: {NOT_INSTALLED}", "NumPy": "numpy"}


def test_environment_variable_with_numba(numba_kernel):
    r = _python(CALLS, None)
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert _kernels_run(r.stdout) == {"None": "numba", "auto": "numba", "numpy": "numpy",
                                      "numba": "numba", "NumPy": "numpy"}


def test_bad_environment_variable_in_the_cli(tmp_path, monkeypatch, capsys):
    from planecal.cli import main

    touches = str(tmp_path / "t.csv")
    assert main(["simulate", "--robot", "puma560", "--grid", "0x0", "--random", "40",
                 "--out", touches]) == 0
    capsys.readouterr()
    monkeypatch.setenv(KERNEL_ENV, "fastest")
    rc = main(["calibrate", "--robot", "puma560", "--data", touches, "--fix", "a2",
               "--out", str(tmp_path / "RESULT.json")])
    assert rc == 2
    assert capsys.readouterr().err.splitlines() == [
        "planecal: error: PLANECAL_KERNEL='fastest' is not a kernel: use auto, numpy or numba "
        "(or unset PLANECAL_KERNEL)"]


def test_import_planecal_does_not_import_numba():
    code = ("import os, sys, numpy as np\n"
            "import planecal, planecal.core.kinematics as k, planecal.identification.identify\n"
            "assert 'numba' not in sys.modules, 'imported at import'\n"
            "os.environ['PLANECAL_KERNEL'] = 'numpy'\n"
            "k.tip_jacobian(np.zeros((7, 5)), np.zeros((3, 6)))\n"
            "k.tip_position(np.zeros((7, 5)), np.zeros((3, 6)))\n"
            "assert 'numba' not in sys.modules, 'imported by the numpy kernel'\n")
    r = _python(code, "auto")
    assert r.returncode == 0, r.stderr


def test_no_warnings_where_numba_cannot_cache(numba_kernel, tmp_path):
    # no cache folder numba can use: it refuses cache=True (RuntimeError), and the kernel
    # compiles without a cache, silently (-W error turns any warning into a failure)
    (tmp_path / "file").write_text("")  # a file: no folder can be made under it
    r = _python(CALLS, None, NUMBA_CACHE_DIR=str(tmp_path / "file" / "cache"),
                NUMBA_CACHE_LOCATOR_CLASSES="UserProvidedCacheLocator")
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert _kernels_run(r.stdout)["numba"] == "numba"
