"""identification.accuracy: fit of an external instrument frame and a marker on the last link."""

import os
from pathlib import Path

import numpy as np
import pytest

from planecal.data.io import read_touches
from planecal.errors import InputError
from planecal.identification.accuracy import accuracy, fit_external_points, flange_poses
from planecal.robot.convert import to_identification
from planecal.robot.describe import transform_from_xyz_rpy
from planecal.robot.load import load_description

DATA = Path(os.environ.get("PLANECAL_MOTOMAN_DATA", Path(__file__).resolve().parents[1] / ".."
                                                / "shared" / "data" / "motoman"))


def _setup(seed=0, m=60):
    desc = load_description("motoman_right")
    rng = np.random.default_rng(seed)
    th = np.deg2rad(np.column_stack([np.zeros(m), rng.uniform(-40, 40, m),
                                     rng.uniform(-10, 50, m), rng.uniform(-60, 0, m),
                                     rng.uniform(-90, 90, m), rng.uniform(-100, 100, m),
                                     rng.uniform(-180, 180, m)]))
    T = transform_from_xyz_rpy([-2500.0, 800.0, -400.0], np.deg2rad([10.0, -20.0, 130.0]))
    marker = np.array([40.0, -90.0, 330.0])
    F = flange_poses(desc, th)
    pts = (F[:, :3, :3] @ marker + F[:, :3, 3]) @ T[:3, :3].T + T[:3, 3]
    return desc, th, T, marker, pts


def test_known_frame_and_marker_recovered_exactly():
    desc, th, T, marker, pts = _setup()
    rep = accuracy(desc, th, pts)
    assert rep.fit.converged
    np.testing.assert_allclose(rep.fit.marker, marker, atol=1e-6)
    np.testing.assert_allclose(rep.fit.transform, T, atol=1e-6)
    assert rep.rms_mm < 1e-8 and rep.max_mm < 1e-8
    assert rep.interdistance_rms_mm < 1e-8
    assert rep.per_axis_rms_mm.shape == (3,)


def test_noise_gives_its_rms_and_a_marker_std():
    desc, th, T, marker, pts = _setup(1, 200)
    noisy = pts + np.random.default_rng(2).normal(0, 0.05, pts.shape)
    rep = accuracy(desc, th, noisy)
    # 3-D RMS of 3 x N(0, 0.05) residuals with 9 of 600 dof fitted
    assert rep.rms_mm == pytest.approx(0.05 * np.sqrt(3 * (600 - 9) / 600), rel=0.1)
    assert np.all(np.abs(rep.fit.marker - marker) < 5 * rep.fit.marker_std + 1e-9)
    assert np.all(rep.fit.marker_std < 0.1)


def test_identification_model_and_description_agree():
    desc, th, T, marker, pts = _setup(3)
    conv = to_identification(desc, [1.0, 0, 0], [1000.0, 0, 0], towards=np.zeros(3))
    a = accuracy(desc, th, pts + 0.01 * np.sin(np.arange(pts.size)).reshape(pts.shape))
    b = accuracy(conv.model, th, pts + 0.01 * np.sin(np.arange(pts.size)).reshape(pts.shape))
    assert a.rms_mm == pytest.approx(b.rms_mm, rel=1e-6)
    assert a.interdistance_rms_mm == pytest.approx(b.interdistance_rms_mm, rel=1e-6)


def test_bad_shapes():
    with pytest.raises(ValueError):
        fit_external_points(np.zeros((3, 4, 4)), np.zeros((4, 3)))
    with pytest.raises(InputError, match="3 measured point"):  # too few: the user's data
        fit_external_points(np.zeros((3, 4, 4)), np.zeros((3, 3)))
    with pytest.raises(TypeError):
        flange_poses("motoman", np.zeros((1, 7)))


@pytest.mark.skipif(not DATA.is_dir(), reason=f"real Motoman data not found at {DATA}")
def test_nominal_motoman_on_the_leica_points():
    """README of the data: nominal model 0.619 mm (98 grid points) and 0.246 mm (cube)."""
    desc = load_description("motoman_right")

    def load(names):
        ts = [read_touches(DATA / "leica" / n, 7) for n in names]
        return np.vstack([t.theta for t in ts]), np.vstack([t.points for t in ts])

    th, pts = load([f"{p}_grid_run{k}_leica.csv" for p in ("table_high", "wall")
                    for k in (1, 2)])
    grid = accuracy(desc, th, pts)
    assert grid.n_points == 98
    assert grid.rms_mm == pytest.approx(0.619, abs=0.0015)
    th, pts = load(["cube_6x6x6_leica.csv"])
    cube = accuracy(desc, th, pts)
    assert cube.n_points == 212
    assert cube.rms_mm == pytest.approx(0.246, abs=0.0015)
