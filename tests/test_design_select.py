"""The library side of planecal observability, select and plan: observability_report,
generate_candidates, select_touches, and their text reports."""

import json

import numpy as np
import pytest

from planecal.core.problem import PlaneProblem, Touches
from planecal.data.describesim import robot_side
from planecal.data.io import load_model, load_robot
from planecal.data.planespec import planes_from_options
from planecal.data.simulate import TouchPlan, simulate, true_robot
from planecal.design.plan import DESCRIPTION_TILT_DEG, generate_candidates
from planecal.design.select import RANDOM_REFERENCE, select_touches
from planecal.errors import InputError
from planecal.identification.observability import (
    HALVES,
    identifiability,
    indices,
    observability_report,
)
from planecal.output.text import observability_lines, selection_lines
from planecal.robot.describe import RobotDescription
from planecal.studies.experiment import ilm_problem, largest_error, paper_setup, run_experiment


@pytest.fixture(scope="module")
def puma():
    nominal = load_model("puma560")
    sim = simulate(true_robot(nominal, "table3"), TouchPlan(), np.random.default_rng(3),
                   nominal=nominal)
    return nominal, sim.theta_read  # noisy readings: the nominal tips are off the plane


def test_observability_report_fields(puma):
    nominal, theta = puma
    pb = PlaneProblem(model=nominal, theta=theta, fixed=("a2",))
    rep = observability_report(pb, 0.25, np.random.default_rng(0))
    N = len(pb.free)
    assert (rep.robot, rep.poses, rep.free, rep.fixed, rep.sigma) == (
        nominal.name, theta.shape[0], pb.free, ("a2",), 0.25)
    # indices of the plain Jacobian, as a calibration reports them
    ref = indices(pb.jacobian()[0])
    assert rep.indices.O4 == ref.O4 and rep.singular_values.shape == (N,)
    np.testing.assert_array_equal(rep.singular_values, ref.singular_values)
    assert rep.identifiability.ok and rep.identifiability.rank == N
    assert rep.std.shape == rep.half_std.shape == rep.double_std.shape == (N,)
    assert np.all(np.isfinite(rep.std)) and np.all(rep.std > 0)
    np.testing.assert_allclose(rep.double_std, rep.std / np.sqrt(2.0))
    # half the poses: about sqrt(2) x the std of all of them
    ratio = rep.half_std / rep.std
    assert rep.halves == HALVES and np.all((ratio > 1.1) & (ratio < 3.0))
    d = json.loads(json.dumps(rep.as_dict()))
    assert d["poses"] == theta.shape[0] and list(d["predicted_std_mm_mrad"]) == list(pb.free)
    assert d["identifiability"]["ok"] is True
    lines = observability_lines(rep)
    assert lines[0].startswith(f"planecal observability: {nominal.name}, {theta.shape[0]} "
                               f"touches, {N} free parameters, fixed a2")
    assert len([ln for ln in lines if ln.startswith(f"{'a3':>8}")]) == 1


def test_observability_report_scale_uses_projected_jacobian(puma):
    """With noisy readings the plain Jacobian 'sees' the common scale of the lengths through
    the misfit; the report's identifiability (projected Jacobian) does not."""
    nominal, theta = puma
    pb = PlaneProblem(model=nominal, theta=theta)
    rep = observability_report(pb, 0.25, np.random.default_rng(0))
    assert not rep.identifiability.ok
    assert rep.identifiability.null_directions[0].kind == "scale"
    J, _ = pb.jacobian()
    plain = identifiability(J, pb.free, values=pb.phi_bar[pb.free_index()], sigma=0.25)
    assert all(d.kind != "scale" for d in plain.null_directions)
    assert np.isinf(rep.std[pb.free.index("a2")])


def test_observability_report_too_few_for_halves(puma):
    nominal, theta = puma
    pb = PlaneProblem(model=nominal, theta=theta[:30], fixed=("a2",))
    rep = observability_report(pb, 0.25, np.random.default_rng(0))
    assert np.all(np.isinf(rep.half_std)) and np.all(np.isfinite(rep.std))


def test_select_touches_auto_fixes_the_scale_of_recorded_touches(puma):
    """--candidates input: noisy readings; auto-fix still holds one length (the scale)."""
    nominal, theta = puma
    touches = Touches(theta=theta)
    sel = select_touches(nominal, touches, 40, "O4", None, np.random.default_rng(0))
    assert len(sel.auto_fixed) == 1 and sel.auto_fixed[0] in ("a2", "d3", "a3", "d4")
    assert "common scale" in sel.reasons[0]
    assert sel.auto_fixed[0] in sel.problem.fixed and sel.problem.free == sel.free
    assert sel.auto_fixed[0] not in sel.free
    assert sel.count == 40 and sel.candidates == touches.count
    assert np.all(np.diff(sel.indices) > 0)
    assert sel.reference.shape == (RANDOM_REFERENCE,)
    assert sel.exchange.value >= sel.exchange.start_value
    assert sel.exchange.value > np.median(sel.reference)
    assert sel.selected.O4 == pytest.approx(sel.exchange.value, rel=1e-6)
    lines = selection_lines(sel)
    assert lines[0].startswith("no --fix given; auto-fix holds: " + sel.auto_fixed[0])
    assert lines[1].startswith(f"selected 40 of {touches.count} candidates maximising O4")


def test_select_touches_given_fixed_and_count_check(puma):
    nominal, theta = puma
    touches = Touches(theta=theta)
    sel = select_touches(nominal, touches, 30, "O1", ("a2",), np.random.default_rng(1))
    assert sel.auto_fixed == () and sel.reasons == () and "a2" not in sel.free
    assert not selection_lines(sel)[0].startswith("no --fix")
    with pytest.raises(InputError, match=r"option count=5: need 23 \(free parameters\)"):
        select_touches(nominal, touches, 5, "O4", ("a2",))
    with pytest.raises(InputError, match="option index=O9"):
        select_touches(nominal, touches, 30, "O9", ("a2",))


def test_generate_candidates_model_and_description():
    nominal = load_model("puma560")
    rng = np.random.default_rng(0)
    t = generate_candidates(nominal, 50, rng, tilt_max_deg=30.0,
                            region_mm=(-300.0, 300.0, -200.0, 200.0))
    assert t.count == 50 and t.points is not None and t.plane is None
    assert np.all(np.abs(t.points[:, 0]) <= 300.0) and np.all(np.abs(t.points[:, 1]) <= 200.0)
    np.testing.assert_allclose(t.points[:, 2], 0.0, atol=1e-9)
    desc = load_robot("ur5")
    assert isinstance(desc, RobotDescription)
    sides = tuple(robot_side(desc, pl, DESCRIPTION_TILT_DEG, rng)
                  for pl in planes_from_options(None, ["wall: x = 450", "floor: z = 100"]))
    c = generate_candidates(desc, 41, rng, sides=sides)
    assert c.count == 41 and c.plane is not None and c.points is None
    assert (c.plane.count("wall"), c.plane.count("floor")) == (21, 20)
    sel = select_touches(desc, c, 30, "O4", None, rng)
    assert sel.count == 30 and sel.auto_fixed  # a description's scale is held too
    with pytest.raises(InputError, match="robot description: give the touch planes"):
        generate_candidates(desc, 10, rng)
    with pytest.raises(InputError, match="identification model's plane is p_z = 0"):
        generate_candidates(nominal, 10, rng, sides=sides)
    with pytest.raises(InputError, match="must be >= 1"):
        generate_candidates(nominal, 0, rng)


def test_experiment_ilm_problem_and_largest_error():
    setup = paper_setup(load_model("puma560"))
    exp = run_experiment(setup, np.random.default_rng(1))
    pb = ilm_problem(exp)
    assert pb.model is setup.nominal and pb.count == exp.calibration_index.size
    assert pb.test_theta is None and pb.prior_std == exp.results["ilm"].settings["prior_std"]
    nls = exp.results["nls"]
    nm, z = largest_error(nls, setup.true)
    assert nm in nls.free
    assert z == max(abs(nls.values[k] - setup.true.value(k)) / nls.std[k] for k in nls.free)
