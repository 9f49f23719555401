"""calibrate/validate with a robot description (DH in its base frame), several planes."""

import json

import numpy as np
import pytest

from helpers import touches_by_newton
from planecal.cli import main
from planecal.core.problem import Touches
from planecal.data.io import write_touches
from planecal.robot.convert import to_identification
from planecal.robot.describe import description_fk
from planecal.robot.load import load_description


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """Exact touches of the nominal Motoman on two horizontal planes and a wall."""
    d = tmp_path_factory.mktemp("desc")
    desc = load_description("motoman_right")
    rng = np.random.default_rng(0)
    th0 = np.deg2rad(np.column_stack([
        np.zeros(2000), rng.uniform(-40, 40, 2000), rng.uniform(-10, 50, 2000),
        rng.uniform(-60, 0, 2000), rng.uniform(-90, 90, 2000), rng.uniform(-100, 100, 2000),
        rng.uniform(-180, 180, 2000)]))
    tips = description_fk(desc, th0)
    files = []
    for label, normal, q in (("wall", [1, 0, 0], 50), ("high", [0, 0, 1], 65),
                             ("low", [0, 0, 1], 35)):
        normal = np.array(normal, float)
        point = normal * np.percentile(tips @ normal, q)
        conv = to_identification(desc, normal, point, towards=np.zeros(3) + 0.0)
        th = touches_by_newton(conv.model.params, th0, joints=(2, 3))[:40]
        assert len(th) == 40
        p = description_fk(desc, th)
        assert np.abs(p @ normal - normal @ point).max() < 1e-6
        f = d / f"{label}.csv"
        write_touches(f, Touches(theta=th, plane=(label,) * len(th)))
        files.append(str(f))
    return d, files, desc


def test_calibrate_description_exact_data(data):
    d, files, desc = data
    rc = main(["calibrate", "--robot", "motoman_right", "--data", ",".join(files),
               "--reference-plane", "wall", "--auto-fix", "--out", str(d / "r.json"),
               "--export", str(d / "cal.yaml"), "--quiet"])
    assert rc == 0
    res = json.loads((d / "r.json").read_text())
    assert res["assembly"]["case"] == "parallel"
    assert res["assembly"]["frozen_joints"] == [1]
    assert res["rms_after_mm"] < 1e-6
    # the nominal robot is the truth here: every robot correction is ~0
    robot = {k: v for k, v in res["corrections"].items() if "." not in k}
    assert max(abs(v) for v in robot.values()) < 1e-5
    # the exported DH table has the same forward kinematics as the input
    again = load_description(str(d / "cal.yaml"))
    th = np.deg2rad(np.random.default_rng(1).uniform(-90, 90, size=(20, 7)))
    np.testing.assert_allclose(description_fk(again, th), description_fk(desc, th), atol=1e-6)


def test_validate_command(data, capsys):
    d, files, _ = data
    rc = main(["validate", "--robot", "motoman_right", "--run", "a=" + ",".join(files),
               "--auto-fix", "--reference-plane", "wall", "--json", str(d / "v.json")])
    out = capsys.readouterr().out
    assert "leave out high" in out
    res = json.loads((d / "v.json").read_text())
    assert len(res["splits"]) == 3
    assert rc in (0, 1)


def test_description_needs_names_only_in_fix(data, capsys):
    d, files, _ = data
    rc = main(["calibrate", "--robot", "motoman_right", "--data", files[0], "--fix", "a2=3"])
    assert rc == 2 and "names only" in capsys.readouterr().err


def test_observability_with_description_and_planes(data, capsys):
    d, files, _ = data
    rc = main(["observability", "--robot", "motoman_right", "--data", ",".join(files),
               "--reference-plane", "wall", "--json", str(d / "o.json"), "--quiet"])
    assert rc == 0
    res = json.loads((d / "o.json").read_text())
    assert "high.e" in res["free"] and "gamma1" in res["fixed"]  # frozen torso held
    assert not res["identifiability"]["ok"]  # gamma7: the tool point is on the T axis
    names = {p for nd in res["identifiability"]["null_directions"] for p in nd["parameters"]}
    assert "gamma7" in names
