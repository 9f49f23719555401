"""Every export parsed back with the same numbers (issue 26, "What to build" 2 and 4).

For each export format of ``output.robotfile`` (dh, standard_dh, modified_dh,
dh_common_normal, urdf, urdf_calibration, ur) and robots in standard DH, modified DH, a UR
and a URDF, with names that are legal but hostile to every file format (quotes, colons,
braces, '#', '--', '<&>', non-ASCII): a perturbed identification model is exported, read
back by planecal (``robot.load``, ``robot.urdf``, ``robot.ur``) and, for URDF, by yourdfpy,
and its forward kinematics compared with the model's at random readings. The names must
come back unchanged where the format keeps them.
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import yaml
from harness import EXAMPLES, examples
from hypothesis import given, settings
from hypothesis import strategies as st

from planecal.core.kinematics import tip_position
from planecal.errors import InputError
from planecal.output.robotfile import EXPORT_FORMATS, export_robot
from planecal.robot.convert import to_identification
from planecal.robot.describe import description_fk
from planecal.robot.export import placed_base_from_plane
from planecal.robot.load import description_from_dict, load_description
from planecal.robot.ur import description_from_ur_kinematics
from planecal.robot.urdf import description_from_urdf, description_to_urdf

HOSTILE = 'IRB 120: "cell" #1 {a, b} [x] & <y> -- é'
JOINTS = ["A1 (base)", "A:2", "A #3", "'A4'", "A{5}", "Ä6 -- end"]

IRB = {"name": HOSTILE, "frame": "base", "convention": "standard_dh",
       "joints": [{"theta_offset": 0, "d": 290, "a": 0, "alpha": -90},
                  {"theta_offset": -90, "d": 0, "a": 270, "alpha": 0},
                  {"theta_offset": 0, "d": 0, "a": 70, "alpha": -90},
                  {"theta_offset": 0, "d": 302, "a": 0, "alpha": 90},
                  {"theta_offset": 0, "d": 0, "a": 0, "alpha": -90},
                  {"theta_offset": 0, "d": 72, "a": 0, "alpha": 0}],
       "tool": [30, 0, 110],
       "joint_limits": [[-165, 165], [-110, 110], [-110, 70], [-160, 160], [-120, 120],
                        [-400, 400]]}
IRB["joints"] = [{**r, "name": nm} for r, nm in zip(IRB["joints"], JOINTS, strict=True)]
LRMATE = {"name": "LR Mate 200iD: modified DH", "frame": "base", "convention": "modified_dh",
          "joints": [{"theta_offset": 0, "d": 330, "a": 0, "alpha": 0},
                     {"theta_offset": -90, "d": 0, "a": 50, "alpha": -90},
                     {"theta_offset": 0, "d": 0, "a": 330, "alpha": 0},
                     {"theta_offset": 0, "d": 335, "a": 35, "alpha": -90},
                     {"theta_offset": 0, "d": 0, "a": 0, "alpha": 90},
                     {"theta_offset": 0, "d": 80, "a": 0, "alpha": -90}],
          "tool": [20, 0, 100]}
PLANE = {"IRB": ([0, 0, 1.0], [0, 0, 100.0]), "LRMATE": ([1.0, 0, 0], [450, 0, 0]),
         "UR5": ([0, 0, 1.0], [0, 0, -150.0]), "URDF": ([0, 0, 1.0], [0, 0, -150.0])}
FORMATS = {"IRB": ("dh", "standard_dh", "modified_dh", "dh_common_normal", "urdf",
                   "urdf_calibration"),
           "LRMATE": ("dh", "standard_dh", "modified_dh", "dh_common_normal", "urdf",
                      "urdf_calibration"),
           "UR5": ("ur", "dh", "urdf"),
           "URDF": ("urdf", "urdf_calibration", "dh")}
CASES = [(r, f) for r, fs in FORMATS.items() for f in fs]
TOL_MM = {"dh_common_normal": 1e-3}  # 10 decimals of d values near 1e7 mm
"""How close the read-back tip must be (mm); 1e-6 otherwise."""


def test_every_format_is_covered():
    assert {f for _, f in CASES} == set(EXPORT_FORMATS)


@pytest.fixture(scope="module")
def robots(tmp_path_factory):
    d = tmp_path_factory.mktemp("robots")
    ur5 = load_description("ur5")
    urdf = d / "robot.urdf"
    urdf.write_text(description_to_urdf(ur5, name=HOSTILE))
    (d / "urdf.yaml").write_text(
        f"name: {yaml.safe_dump(HOSTILE, default_style=chr(34)).strip()}\nframe: base\n"
        "urdf: robot.urdf\nbase_link: base_link\ntip_link: link_6\ntool: [15, 0, 100]\n")
    return {"IRB": description_from_dict(IRB, "irb.yaml"),
            "LRMATE": description_from_dict(LRMATE, "lrmate.yaml"),
            "UR5": ur5, "URDF": load_description(d / "urdf.yaml")}


def _perturbed(conv, seed: int):
    rng = np.random.default_rng(seed)
    model = conv.model
    free = model.free_names()
    corr = {nm: (0.3 if nm.startswith(("d", "a")) and not nm.startswith("alpha") else 2e-3)
            * rng.normal() for nm in free}
    return model.with_corrections(corr)


def _want(conv, model, readings):
    """(m, 3) tips of the identification model ``model`` in the robot's base frame, mm: the
    export places the calibrated shoulder where the nominal one is (``placement='robot'``)."""
    bfp = placed_base_from_plane(conv, model)
    return tip_position(model.params, readings) @ bfp[:3, :3].T + bfp[:3, 3]


def _read_back(path, fmt, desc):
    """The export as planecal reads it, and the names it kept (None where it keeps none)."""
    if fmt == "ur":
        back = description_from_ur_kinematics(path.read_text(), str(path))
        return back, None
    if fmt.startswith("urdf"):
        base, tip, tool = _urdf_tip(path, desc)
        return description_from_urdf(path, base, tip, tool), None
    back = load_description(path)
    return back, back.meta.get("joint_names")


@pytest.mark.parametrize(("robot", "fmt"), CASES, ids=[f"{r}-{f}" for r, f in CASES])
def test_export_reads_back_with_the_same_numbers(robots, tmp_path, robot, fmt):
    desc = robots[robot]
    normal, point = (np.array(v, dtype=float) for v in PLANE[robot])
    conv = to_identification(desc, normal, point, towards=np.zeros(3) + 2000 * normal)
    model = _perturbed(conv, 1)
    path = tmp_path / ("robot.urdf" if fmt.startswith("urdf") else "robot.yaml")
    try:
        export_robot(str(path), conv, model, fmt=fmt,
                     ur_hash="calib_12788084448423163542" if fmt == "ur" else None)
    except InputError as err:  # the one documented refusal: modified DH without a beta
        assert fmt == "modified_dh" and "beta" in str(err), err
        pytest.skip(f"refused as documented: {err}")
    back, names = _read_back(path, fmt, desc)
    r = np.random.default_rng(2).uniform(-2.5, 2.5, (30, desc.n_joints))
    got, want = description_fk(back, r), _want(conv, model, r)
    rising = None
    if fmt == "urdf_calibration":  # joint position = reading + rising
        import xml.etree.ElementTree as ET

        tags = [j.find("calibration") for j in ET.parse(path).getroot().iter("joint")
                if j.get("type") == "revolute"]
        rising = np.array([0.0 if t is None else float(t.get("rising")) for t in tags])
        got = description_fk(back, r + rising)
    np.testing.assert_allclose(got, want, atol=TOL_MM.get(fmt, 1e-6))
    if fmt in ("dh", "standard_dh", "modified_dh", "dh_common_normal") and robot != "URDF":
        assert back.name.startswith(desc.name)
        assert names == desc.meta.get("joint_names")
    if fmt.startswith("urdf"):
        _check_yourdfpy(path, desc, r, want, rising)


def _urdf_tip(path, desc):
    """(base link, tip link, probe point in it (mm)) of an exported URDF: a URDF written from
    a DH table ends in a ``probe`` link; the user's own URDF, patched, keeps its links and
    states the calibrated probe point in its comment."""
    base = desc.meta.get("base_link", "base_link")
    if desc.convention != "urdf":
        return base, "probe", np.zeros(3)
    tip = desc.meta["tip_link"]
    m = re.search(rf"probe tool point in {re.escape(tip)}: \[([^\]]*)\] mm", path.read_text())
    assert m, "the patched URDF states the calibrated probe point"
    return base, tip, np.array([float(v) for v in m.group(1).split(",")])


def _check_yourdfpy(path, desc, readings, want, rising):
    yourdfpy = pytest.importorskip("yourdfpy")
    urdf = yourdfpy.URDF.load(str(path), load_meshes=False)
    joints = [j for j in urdf.robot.joints if j.type == "revolute"]
    base, tip, tool = _urdf_tip(path, desc)
    for k in range(0, len(readings), 6):
        q = readings[k] + (0 if rising is None else rising)
        urdf.update_cfg(dict(zip([j.name for j in joints], q, strict=True)))
        t = urdf.get_transform(tip, base)
        np.testing.assert_allclose(1000.0 * t[:3, 3] + t[:3, :3] @ tool, want[k], atol=1e-6)


NAME_CHARS = st.characters(blacklist_categories=("Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"))


@settings(max_examples=examples(8), deadline=None, derandomize=not EXAMPLES, database=None)
@given(robot_name=st.text(NAME_CHARS, min_size=1, max_size=30).filter(str.strip),
       joint=st.text(NAME_CHARS, min_size=1, max_size=12).filter(
           lambda s: s.strip() and not set(s) & set(",.=")))
def test_any_legal_name_survives_yaml_and_urdf(robot_name, joint):
    """A name planecal accepts is written so that it reads back identical (DH YAML) and the
    URDF stays well-formed XML with the same numbers."""
    doc = {**IRB, "name": robot_name,
           "joints": [{**r, "name": f"{joint}{k}"} for k, r in enumerate(IRB["joints"])]}
    desc = description_from_dict(doc, "fuzz.yaml")
    from planecal.robot.describe import description_to_yaml

    back = description_from_dict(yaml.safe_load(description_to_yaml(desc)), "back.yaml")
    assert back.name == desc.name and back.meta["joint_names"] == desc.meta["joint_names"]
    np.testing.assert_allclose(back.table, desc.table, atol=1e-9)
    import xml.etree.ElementTree as ET

    root = ET.fromstring(description_to_urdf(desc, comment=f"from {robot_name} --"))
    assert root.get("name") == desc.name
    assert [j.get("name") for j in root.iter("joint")][:6] == list(desc.meta["joint_names"])
    r = np.random.default_rng(0).uniform(-math.pi, math.pi, (5, 6))
    assert np.all(np.isfinite(description_fk(desc, r)))
