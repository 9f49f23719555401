"""design.clearance: planned touches keep clear of the robot's base and of the planes."""

from __future__ import annotations

import numpy as np
import pytest

from planecal.data.describesim import robot_side
from planecal.data.io import load_model, load_robot
from planecal.data.planespec import parse_plane_option
from planecal.design.clearance import (
    KeepOut,
    axis_distance,
    description_arm,
    description_keep_out,
    model_keep_out,
    plane_clearance,
    violations,
)
from planecal.design.plan import generate_candidates
from planecal.errors import InputError
from planecal.robot.describe import description_fk


def _box() -> KeepOut:
    """First axis = the z axis; a table z = 0 (robot above) and a wall x = 400 (robot at
    smaller x)."""
    return KeepOut(axis_point=np.zeros(3), axis_dir=np.array([0, 0, 1.0]),
                   labels=("table", "wall"), points=np.array([[0, 0, 0.0], [400, 0, 0]]),
                   inward=np.array([[0, 0, -1.0], [1, 0, 0]]))


def test_distances():
    k = _box()
    pts = np.array([[30, 40, 7.0], [300, 0, 50]])
    np.testing.assert_allclose(axis_distance(k, pts), [50, 300])
    np.testing.assert_allclose(plane_clearance(k, pts), [[7, 370], [50, 100]])


def test_violations_name_what_and_how_far():
    k = _box()
    tips = np.array([[200, 0, 0.0],     # clear
                     [40, 30, 0.0],     # 50 mm from the first axis
                     [390, 0, 0.0],     # 10 mm before the wall
                     [400, 0, 300.0],   # on the wall, 300 mm above the table: clear
                     [420, 0, 0.0]])    # behind the wall
    why = violations(k, tips, ("table", "table", "table", "wall", "table"))
    assert why[0] == "" and why[3] == ""
    assert "50 mm from the first joint axis" in why[1]
    assert "tip 10 mm before plane 'wall' (keep 20 mm)" in why[2]
    assert "tip -20 mm before plane 'wall'" in why[4]
    # a table touch 160 mm out: its approach segment (straight up) stays 160 mm out
    assert violations(k, np.array([[160, 0, 0.0]]), ("table",)) == ("",)
    # a wall touch whose approach (50 mm towards -x) stays clear of the table
    assert violations(k, np.array([[400, 0, 30.0]]), ("wall",)) == ("",)
    # ... but the arm below the table is named
    arm = np.array([[[200, 0, 100.0], [250, 0, -5.0]]])
    assert "arm -5 mm before plane 'table'" in violations(k, tips[:1], ("table",), arm=arm)[0]
    with pytest.raises(InputError, match="not among the planes"):
        violations(k, tips[:1], ("floor",))
    with pytest.raises(InputError, match=">= 0"):
        KeepOut(np.zeros(3), np.array([0, 0, 1.0]), ("",), np.zeros((1, 3)),
                np.array([[0, 0, -1.0]]), body_mm=-1)


def test_generated_candidates_keep_clear():
    """Candidates of a description on the table it stands on and a wall: none within 150
    mm of the first axis, none with its tip or arm behind a plane."""
    desc = load_robot("ur5")
    rng = np.random.default_rng(0)
    sides = tuple(robot_side(desc, parse_plane_option(t), 45.0, rng)
                  for t in ("table: z = -100", "wall: x = 450"))
    k = description_keep_out(desc, sides)
    c = generate_candidates(desc, 40, rng, sides=sides, keep_out=k)
    assert c.count == 40 and c.plane.count("table") == 20
    tips = description_fk(desc, c.theta)
    assert np.hypot(tips[:, 0], tips[:, 1]).min() >= 150
    arm = description_arm(desc, c.theta)
    assert arm[..., 0].max() <= 450 - 20 and arm[..., 2].min() >= -100 + 20
    assert all(r == "" for r in violations(k, tips, c.plane, arm=arm))
    # without the keep-out the same draws come near the base (the table under the robot)
    free = generate_candidates(desc, 40, np.random.default_rng(0), sides=sides)
    near = np.hypot(*description_fk(desc, free.theta)[:, :2].T)
    assert near.min() < 150


def test_refused_when_nothing_keeps_clear():
    desc = load_robot("ur5")
    rng = np.random.default_rng(1)
    sides = (robot_side(desc, parse_plane_option("table: z = -100"), 45.0, rng),)
    k = description_keep_out(desc, sides, body_mm=2000.0)
    with pytest.raises(InputError, match="keep clear of the robot's base"):
        generate_candidates(desc, 20, rng, sides=sides, keep_out=k)


def test_model_keep_out_is_in_frame_minus_one():
    puma = load_model("puma560")
    k = model_keep_out(puma)
    np.testing.assert_allclose(k.inward, [[0, 0, -1]])
    assert abs(np.linalg.norm(k.axis_dir) - 1) < 1e-12
    c = generate_candidates(puma, 40, np.random.default_rng(2), keep_out=k)
    assert c.count == 40 and np.all(axis_distance(k, c.points) >= 150)


def test_motoman_touches_its_table_from_above():
    """The robot's side of a plane is the side of its shoulder (joint 2's axis where the
    link to joint 3 leaves it, 1.1 m up on the Motoman), not of a DH origin 263 mm below its
    base: a table at 595 mm is touched from above, as in the real data (ball centres about
    58 mm above it), and its touches keep the arm above it."""
    desc = load_robot("motoman_right")
    rng = np.random.default_rng(3)
    side = robot_side(desc, parse_plane_option("table_low: z = 595"), 45.0, rng)
    np.testing.assert_allclose(side.inward, [0, 0, -1], atol=1e-12)
    k = description_keep_out(desc, (side,))
    c = generate_candidates(desc, 12, rng, sides=(side,), keep_out=k)
    assert description_fk(desc, c.theta)[:, 2].min() > 595
    assert description_arm(desc, c.theta)[..., 2].min() >= 595 + 20
