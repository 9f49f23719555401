import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from planecal.core.kinematics import tip_position
from planecal.data.io import load_model
from planecal.errors import InputError
from planecal.robot.convert import fit_plane, to_identification
from planecal.robot.describe import description_fk, description_to_yaml, from_standard_dh
from planecal.robot.export import ExportError, placed_base_from_plane, to_description
from planecal.robot.load import description_from_dict, load_description
from planecal.robot.urdf import description_from_urdf, description_to_urdf

ARMS = ("puma560_dh", "motoman_right", "ur5", "kuka_kr16")
# (normal, point, expected case); normals in several orientations, both signs
PLANES = [
    ([0, 0, 1], [0, 0, -400], "perpendicular"),
    ([0, 0, -1], [100, 50, 300], "perpendicular"),
    ([0.2, -0.1, 1], [0, 0, -200], "perpendicular"),
    ([1, 0, 0], [1200, 0, 0], "parallel"),
    ([0, -1, 0], [0, -900, 0], "parallel"),
    ([0.7, 0.6, 0.3], [800, 700, 0], "parallel"),
]


def _in_plane(conv, points_base):
    t = conv.plane_from_base
    return points_base @ t[:3, :3].T + t[:3, 3]


def _assert_defined_zero(model):
    for nm in model.defined_names():
        assert model.value(nm) == 0.0, nm


@pytest.fixture(scope="module")
def puma_conv():
    return to_identification(load_description("puma560_dh"), [0, 1, 0], [0, -740, 0])


def test_puma_gives_seed_table_1(puma_conv):
    table1 = load_model("puma560")
    assert puma_conv.case == "parallel"
    assert puma_conv.model.conventions == table1.conventions
    np.testing.assert_allclose(puma_conv.model.params, table1.params, atol=1e-9)
    for nm, v in (("d3", 149.09), ("a2", 431.8), ("a3", -20.32), ("d4", 433.07),
                  ("d0", 740.0), ("a6", -12.0), ("d6", 175.25)):
        assert puma_conv.model.value(nm) == pytest.approx(v, abs=1e-9)
    assert any("row 2" in s and "Hayati" in s for s in puma_conv.notes)


@pytest.mark.parametrize("arm", ARMS)
@pytest.mark.parametrize(("normal", "point", "case"), PLANES)
def test_round_trip_fk(arm, normal, point, case):
    desc = load_description(arm)
    conv = to_identification(desc, np.array(normal, float), np.array(point, float))
    assert conv.case == case
    _assert_defined_zero(conv.model)
    rng = np.random.default_rng(abs(hash((arm, case))) % 2**32)
    r = rng.uniform(-np.pi, np.pi, (200, desc.n_joints))
    np.testing.assert_allclose(tip_position(conv.model.params, r),
                               _in_plane(conv, description_fk(desc, r)), rtol=0, atol=1e-9)
    # frame -1 is on the plane: the plane point has z = 0 in it, and z_-1 is the normal
    assert abs(_in_plane(conv, np.array([point], float))[0, 2]) < 1e-9
    nz = conv.base_from_plane[:3, 2]
    assert abs(abs(nz @ normal) - np.linalg.norm(normal)) < 1e-12
    # every gamma_j the rules chose lies in (-90, 90] deg
    g = conv.model.params[:, 0]
    assert np.all(g > -np.pi / 2) and np.all(g <= np.pi / 2 + 1e-12)


def test_hayati_rows_where_axes_are_parallel():
    expect = {"puma560_dh": (2,), "motoman_right": (3,), "ur5": (2, 3), "kuka_kr16": (2,)}
    for arm, rows in expect.items():
        conv = to_identification(load_description(arm), [1, 0, 0], [2000, 0, 0])
        hay = tuple(j for j in range(1, conv.model.n_joints + 1)
                    if conv.model.conventions[j] == "hayati")
        assert hay == rows, arm
        assert conv.model.conventions[0] == "dh"


def test_offset_along_parallel_axes_moves_to_next_row():
    # UR5: axes 2, 3, 4 parallel; the 109.15 mm offset along them lands in d4 (first DH row)
    conv = to_identification(load_description("ur5"), [1, 0, 0], [2000, 0, 0])
    m = conv.model
    assert m.value("d4") == pytest.approx(109.15, abs=1e-9)
    # the sign of a_j follows the x axes the gamma rule chose (here x_1 = -x_base)
    assert m.value("a2") == pytest.approx(425.0, abs=1e-9)
    assert m.value("a3") == pytest.approx(392.25, abs=1e-9)
    assert m.value("d2") == 0.0 and m.value("d3") == 0.0


def test_normal_sign_does_not_matter():
    desc = load_description("motoman_right")
    a = to_identification(desc, [0, 0, 1], [0, 0, 300])
    b = to_identification(desc, [0, 0, -1], [0, 0, 300])
    np.testing.assert_allclose(a.model.params, b.model.params, atol=1e-12)
    np.testing.assert_allclose(a.plane_from_base, b.plane_from_base, atol=1e-12)
    # z_-1 points to the robot's side; with towards given, to that point
    for nrm in ([0, 0, 1], [0, 0, -1]):
        up = to_identification(desc, nrm, [0, 0, 300], towards=[0, 0, 1000])
        down = to_identification(desc, nrm, [0, 0, 300], towards=[0, 0, -1000])
        assert up.base_from_plane[:3, 2] @ [0, 0, 1] > 0.99
        assert down.base_from_plane[:3, 2] @ [0, 0, 1] < -0.99
    with pytest.raises(InputError, match="towards lies on the plane"):
        to_identification(desc, [0, 0, 1], [0, 0, 300], towards=[5, 5, 300])


def test_in_between_plane_is_refused_and_thresholds_checked():
    desc = load_description("puma560_dh")
    n45 = [0, 1, 1]  # axis 1 (z) at 45 deg to this plane
    with pytest.raises(InputError, match="neither nearly parallel"):
        to_identification(desc, n45, [0, -500, -500], parallel_deg=30, perpendicular_deg=30)
    assert to_identification(desc, n45, [0, -500, -500]).case in ("parallel", "perpendicular")
    with pytest.raises(InputError, match="overlap"):
        to_identification(desc, [0, 0, 1], [0, 0, 0], parallel_deg=60, perpendicular_deg=60)
    with pytest.raises(InputError, match="parallel_axes_deg"):
        to_identification(desc, [0, 0, 1], [0, 0, 0], parallel_axes_deg=0)
    with pytest.raises(InputError, match="normal"):
        to_identification(desc, [0, 0, 0], [0, 0, 0])


def test_parallel_axes_threshold_switches_row():
    desc = load_description("motoman_right")  # axes 1 and 2 are 15 deg apart
    dh = to_identification(desc, [1, 0, 0], [2000, 0, 0])
    hay = to_identification(desc, [1, 0, 0], [2000, 0, 0], parallel_axes_deg=20)
    assert dh.model.conventions[1] == "dh" and hay.model.conventions[1] == "hayati"
    assert dh.axis_angles_deg[0] == pytest.approx(15.0)
    r = np.random.default_rng(2).uniform(-3, 3, (50, 7))
    np.testing.assert_allclose(tip_position(hay.model.params, r),
                               _in_plane(hay, description_fk(desc, r)), atol=1e-9)
    _assert_defined_zero(hay.model)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_random_dh_tables_round_trip(seed):
    _round_trip(seed)


@pytest.mark.xfail(strict=True, reason="known, open: on this random table the modified-DH "
                   "common-normal export is off by 0.84 um (about 1 in 3000 random tables; "
                   "standard DH with beta and the general form are exact to 1e-11 mm)")
def test_random_dh_table_common_normal_precision_case():
    _round_trip(22092301)


def _round_trip(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 8))
    alphas = rng.choice([0.0, np.pi / 2, -np.pi / 2, np.pi, 0.3, -1.2], size=n)
    alphas += rng.normal(scale=0.02, size=n) * rng.integers(0, 2, n)
    table = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.normal(scale=300, size=n),
                             rng.normal(scale=300, size=n), alphas, np.zeros(n)])
    desc = from_standard_dh("rand", table, rng.normal(scale=100, size=3),
                            signs=rng.choice([-1.0, 1.0], n))
    normal = rng.normal(size=3)
    conv = to_identification(desc, normal, normal / np.linalg.norm(normal) * -3000)
    _assert_defined_zero(conv.model)
    r = rng.uniform(-np.pi, np.pi, (30, n))
    np.testing.assert_allclose(tip_position(conv.model.params, r),
                               _in_plane(conv, description_fk(desc, r)), atol=1e-9)
    for convention, hay, tol in (("standard_dh", "beta", 1e-8), ("general", "raise", 1e-8),
                                 ("modified_dh", "common_normal", 1e-6)):
        back = to_description(conv, conv.model, convention, hayati=hay)
        np.testing.assert_allclose(description_fk(back, r), description_fk(desc, r), atol=tol)


# -- export ------------------------------------------------------------------------------
@pytest.mark.parametrize("arm", ARMS)
def test_nominal_export_gives_back_the_table(arm):
    desc = load_description(arm)
    for normal, point, _ in (PLANES[0], PLANES[5]):
        conv = to_identification(desc, normal, point)
        back = to_description(conv, conv.model, "standard_dh")
        np.testing.assert_allclose(back.table, desc.table, atol=1e-9)
        np.testing.assert_allclose(back.base, np.eye(4), atol=1e-9)
        np.testing.assert_allclose(back.tool, desc.tool, atol=1e-9)
        r = np.random.default_rng(4).uniform(-3, 3, (50, desc.n_joints))
        mod = to_description(conv, conv.model, "modified_dh")
        again = description_from_dict(yaml.safe_load(description_to_yaml(mod)), "m.yaml")
        np.testing.assert_allclose(description_fk(again, r), description_fk(desc, r), atol=1e-8)


def _calibrated(conv, rng, scale=2e-3):
    m = conv.model
    vec = m.vector + rng.normal(scale=scale, size=m.vector.size) * np.where(
        [nm.startswith(("d", "a")) and not nm.startswith("alpha") for nm in m.names], 500, 1)
    for nm in m.defined_names():
        vec[m.index(nm)] = 0.0
    return m.with_vector(vec)


@pytest.mark.parametrize("arm", ARMS)
def test_calibrated_export(arm):
    desc = load_description(arm)
    conv = to_identification(desc, [1, 0.1, 0], [1500, 0, 0])
    rng = np.random.default_rng(11)
    cal = _calibrated(conv, rng)
    r = rng.uniform(-3, 3, (50, desc.n_joints))
    bfp = placed_base_from_plane(conv, cal)  # the calibrated first link on the nominal one
    want = tip_position(cal.params, r) @ bfp[:3, :3].T + bfp[:3, 3]
    plane = conv.base_from_plane  # the nominal plane fit: placement='plane'
    np.testing.assert_allclose(
        description_fk(to_description(conv, cal, hayati="beta", placement="plane"), r),
        tip_position(cal.params, r) @ plane[:3, :3].T + plane[:3, 3], atol=1e-9)
    with pytest.raises(ExportError, match="Hayati row with beta"):
        to_description(conv, cal)
    beta = to_description(conv, cal, hayati="beta")
    np.testing.assert_allclose(description_fk(beta, r), want, atol=1e-9)
    text = description_to_yaml(beta)
    assert "beta:" in text
    again = description_from_dict(yaml.safe_load(text), "b.yaml")
    np.testing.assert_allclose(description_fk(again, r), want, atol=1e-7)
    cn = to_description(conv, cal, hayati="common_normal")
    assert cn.meta["max_abs_d"] > 1e4  # nearly parallel axes: the common normal is far away
    np.testing.assert_allclose(description_fk(cn, r), want, atol=1e-4)
    for c in ("modified_dh",):
        np.testing.assert_allclose(
            description_fk(to_description(conv, cal, c, hayati="common_normal"), r), want,
            atol=1e-4)
    gen = to_description(conv, cal, "general")
    np.testing.assert_allclose(description_fk(gen, r), want, atol=1e-9)
    # modified DH with Hayati's beta before the joint rotation: exact, and read back
    mod = to_description(conv, cal, "modified_dh", hayati="beta")
    np.testing.assert_allclose(description_fk(mod, r), want, atol=1e-9)
    again = description_from_dict(yaml.safe_load(description_to_yaml(mod)), "m.yaml")
    np.testing.assert_allclose(description_fk(again, r), want, atol=1e-7)
    # the first link sits where the nominal one is: base, joint 1's offset and d nominal
    np.testing.assert_array_equal(beta.base, desc.base)
    np.testing.assert_array_equal(beta.table[0, :2], desc.table[0, :2])


def test_urdf_export_round_trip(tmp_path):
    yourdfpy = pytest.importorskip("yourdfpy")
    desc = load_description("kuka_kr16")  # has negative joint signs
    conv = to_identification(desc, [0, 0, 1], [0, 0, -100])
    cal = _calibrated(conv, np.random.default_rng(12))
    gen = to_description(conv, cal, "general")
    path = tmp_path / "cal.urdf"
    path.write_text(description_to_urdf(gen))
    back = description_from_urdf(path, "base_link", "probe", [0, 0, 0])
    r = np.random.default_rng(13).uniform(-3, 3, (20, 6))
    np.testing.assert_allclose(description_fk(back, r), description_fk(gen, r), atol=1e-9)
    ref = yourdfpy.URDF.load(str(path), load_meshes=False)
    ref.update_cfg(r[0])
    np.testing.assert_allclose(1000 * ref.get_transform("probe", "base_link")[:3, 3],
                               description_fk(gen, r[:1])[0], atol=1e-9)


# -- plane fit ---------------------------------------------------------------------------
def test_fit_plane():
    rng = np.random.default_rng(21)
    n = np.array([0.3, -0.2, 0.93])
    n /= np.linalg.norm(n)
    u = np.cross(n, [1, 0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(n, u)
    c = np.array([100.0, -50.0, 20.0])
    uv = rng.uniform(-300, 300, (400, 2))
    pts = c + uv[:, :1] * u + uv[:, 1:] * v
    nn, pp, rms = fit_plane(pts)
    assert rms < 1e-10 and abs(abs(nn @ n) - 1) < 1e-12 and nn[2] > 0
    assert abs((pp - c) @ n) < 1e-9
    noisy = pts + rng.normal(scale=0.5, size=(400, 1)) * n
    nn, pp, rms = fit_plane(noisy)
    assert 0.4 < rms < 0.6
    assert math.degrees(math.acos(min(1, abs(nn @ n)))) < 0.05
    with pytest.raises(InputError, match="collinear"):
        fit_plane(np.outer(np.arange(5.0), [1, 2, 3]))
    with pytest.raises(InputError, match="at least 3"):
        fit_plane(np.zeros((2, 3)))


def test_motoman_conversions():
    desc = load_description("motoman_right")
    hor = to_identification(desc, [0, 0, 1], [0, 0, -500])
    ver = to_identification(desc, [1, 0, 0], [1000, 0, 0])
    assert hor.case == "perpendicular" and ver.case == "parallel"
    assert hor.model.conventions == ("hayati", "dh", "dh", "hayati", "dh", "dh", "dh", "dh")
    assert ver.model.conventions == ("dh", "dh", "dh", "hayati", "dh", "dh", "dh", "dh")
    for c in (hor, ver):
        assert abs(c.model.value("a3")) == pytest.approx(614.0, abs=1e-9)  # L-U, Hayati row
        assert c.model.value("d7") == pytest.approx(200.0 + 354.0, abs=1e-9)
        assert c.model.meta["ball_radius"] == 58


@pytest.mark.parametrize(
    ("normal", "case"), [([0, 0, 1], "perpendicular"), ([1, 0, 0], "parallel")]
)
def test_first_two_axes_parallel(normal, case):
    # a SCARA-like start: axes 1 and 2 parallel, so row 1 is Hayati in both base cases
    table = [[0.3, 400, 350, 0, 0], [0.1, 50, 300, np.pi / 2, 0], [0, 0, 100, -np.pi / 2, 0]]
    desc = from_standard_dh("scara-ish", np.array(table), np.array([10.0, 5, 80]))
    conv = to_identification(desc, normal, np.array(normal) * -2000.0)
    assert conv.case == case and conv.model.conventions[1] == "hayati"
    _assert_defined_zero(conv.model)
    r = np.random.default_rng(9).uniform(-3, 3, (50, 3))
    np.testing.assert_allclose(tip_position(conv.model.params, r),
                               _in_plane(conv, description_fk(desc, r)), atol=1e-9)
