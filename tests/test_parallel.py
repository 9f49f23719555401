"""Studies on local processes and on dask.distributed give the same numbers to the last digit."""

import json
import sys

import numpy as np
import pytest

from planecal.cli import main
from planecal.data.io import load_model
from planecal.data.simulate import TouchPlan, true_robot
from planecal.design.benefit import selection_benefit
from planecal.design.parallel import DASK_MISSING, SchedulerError, map_tasks
from planecal.design.poses import pose_study
from planecal.studies.experiment import montecarlo, paper_setup


def _square(x):
    return x * x


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as lc:
        yield lc.scheduler_address


def test_map_tasks_backends_agree(cluster):
    tasks = list(range(7))
    ticks = []
    want = [t * t for t in tasks]
    assert map_tasks(_square, tasks) == want
    assert map_tasks(_square, tasks, jobs=2) == want
    assert map_tasks(_square, tasks, scheduler=cluster, progress=ticks.append) == want
    assert sum(ticks) == len(tasks)


def _same(a, b):
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_montecarlo_dask_equals_jobs(cluster):
    setup = paper_setup(load_model("puma560"), methods=("nls",))
    local = montecarlo(setup, 4, np.random.default_rng(11), jobs=2)
    dask = montecarlo(setup, 4, np.random.default_rng(11), scheduler=cluster)
    for meth, s in local.summaries.items():
        d = dask.summaries[meth]
        _same(s.chi2, d.chi2)
        _same(s.rms_after, d.rms_after)
        assert s.rows == d.rows


def test_pose_study_dask_equals_jobs(cluster):
    puma = load_model("puma560")
    kw = dict(candidates=300, sizes=range(40, 81, 20), draws=5, grids=((5, 10),),
              grid_draws=2)
    steps = []
    one = pose_study(puma, TouchPlan(), np.random.default_rng(5), jobs=1, **kw)
    two = pose_study(puma, TouchPlan(), np.random.default_rng(5), jobs=2, **kw)
    dask = pose_study(puma, TouchPlan(), np.random.default_rng(5), scheduler=cluster,
                      progress=steps.append, **kw)
    assert sum(steps) == 3 + 1  # study_steps: sizes + grids
    for other in (two, dask):
        for f in ("nai", "grid_nai", "random_at_grid", "paper_nai"):
            _same(getattr(one, f), getattr(other, f))
        assert one.full_nai == other.full_nai


def test_selection_benefit_dask_equals_jobs(cluster):
    puma = load_model("puma560")
    kw = dict(count=60, candidates=300, trials=3, workspace=100)
    local = selection_benefit(puma, true_robot(puma), np.random.default_rng(7), **kw)
    dask = selection_benefit(puma, true_robot(puma), np.random.default_rng(7),
                             scheduler=cluster, **kw)
    for a, b in ((local.selected, dask.selected), (local.paper, dask.paper)):
        _same(a.rms_error, b.rms_error)
        _same(a.workspace_rms, b.workspace_rms)
        _same(a.plane_rms, b.plane_rms)
        assert a.converged == b.converged


def test_cli_montecarlo_scheduler_same_json(cluster, tmp_path):
    common = ["montecarlo", "--trials", "3", "--methods", "nls", "--seed", "2", "--quiet"]
    assert main(common + ["--jobs", "2", "--json", str(tmp_path / "j.json")]) == 0
    assert main(common + ["--scheduler", cluster, "--json", str(tmp_path / "d.json")]) == 0
    assert json.loads((tmp_path / "j.json").read_text()) == json.loads(
        (tmp_path / "d.json").read_text())


def test_scheduler_without_dask_is_one_line_exit_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed fails
    with pytest.raises(SchedulerError, match="pip install"):
        map_tasks(_square, [1], scheduler="tcp://127.0.0.1:1")
    rc = main(["montecarlo", "--trials", "2", "--jobs", "1", "--methods", "nls", "--quiet",
               "--scheduler", "tcp://127.0.0.1:1"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and DASK_MISSING in err


def _tip_z(seed: int) -> float:
    """A worker's task that runs the numba kernel's parallel loop (module level: picklable)."""
    from planecal.core.kinematics import tip_position, use_kernel

    theta = np.random.default_rng(seed).uniform(-1, 1, (60_000, 6))
    with use_kernel("numba"):
        return float(tip_position(load_model("puma560").params, theta)[:, 2].sum())


def test_local_workers_after_the_numba_kernel_ran():
    """Once this process has run numba's parallel kernels (OpenMP threads), forked workers
    would abort ("fork() called from a process already using GNU OpenMP"): map_tasks
    starts them from a fork server instead, and they give the same results."""
    import importlib.util

    from planecal.core import kinematics

    if importlib.util.find_spec("numba") is None:
        pytest.skip("numba is not installed")
    here = [_tip_z(s) for s in (1, 2, 3)]  # loads and runs the numba kernel here
    assert kinematics.numba_loaded()
    assert map_tasks(_tip_z, [1, 2, 3], jobs=2) == here
