"""End-to-end through the planecal command."""

import json
import os

import numpy as np
import pytest

from planecal.cli import main

RESULT_KEYS = {"method", "parameters", "corrections", "std", "fixed", "rms_before_mm",
               "rms_after_mm", "rms_test_mm", "chi2", "chi2_expected", "condition_number",
               "noise_amplification_index", "iterations", "converged", "poses", "observability"}


@pytest.fixture(scope="module")
def touches(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim")
    assert main(["simulate", "--robot", "puma560", "--grid", "6x8", "--random", "32",
                 "--seed", "3", "--out", str(d / "t.csv"), "--true-out", str(d / "true.yaml")]) == 0
    assert main(["simulate", "--robot", "puma560", "--grid", "0x0", "--random", "20",
                 "--seed", "4", "--true", str(d / "true.yaml"), "--out", str(d / "test.csv")]) == 0
    return d


def test_simulate_calibrate_round_trip(touches, capsys):
    d = touches
    rc = main(["calibrate", "--robot", "puma560", "--data", str(d / "t.csv"), "--fix", "a2",
               "--plane-noise-mm", "0.25", "--test", str(d / "test.csv"),
               "--out", str(d / "r.json"), "--model-out", str(d / "cal.yaml")])
    assert rc == 0
    res = json.loads((d / "r.json").read_text())
    assert RESULT_KEYS <= set(res)
    assert set(res["observability"]) >= {"O1", "O2", "O3", "O4", "O5", "A_optimality"}
    assert res["method"] == "nls" and res["poses"] == 80 and res["fixed"] == ["a2"]
    assert res["rms_after_mm"] < 0.4 < res["rms_before_mm"]
    assert res["rms_test_mm"] < 0.5
    # the calibrated model is a valid model file: calibrating again from it changes little
    rc = main(["calibrate", "--robot", str(d / "cal.yaml"), "--data", str(d / "t.csv"),
               "--fix", "a2", "--out", str(d / "r2.json")])
    assert rc == 0
    res2 = json.loads((d / "r2.json").read_text())
    assert max(abs(v) for k, v in res2["corrections"].items()) < 1e-6
    out = capsys.readouterr().out
    assert "RMS plane distance" in out


def test_ilm_through_cli(touches):
    d = touches
    rc = main(["calibrate", "--robot", "puma560", "--data", str(d / "t.csv"), "--fix", "a2",
               "--method", "ilm", "--plane-noise-mm", "0.25", "--joint-noise-mrad", "0.1",
               "--prior-std", "inf,inf", "--out", str(d / "ilm.json")])
    assert rc == 0
    res = json.loads((d / "ilm.json").read_text())
    assert res["method"] == "ilm"
    assert res["chi2_expected"] == 80 - 23
    assert len(res["theta_corrected_deg"]) == 80


def test_scale_not_fixed_is_an_error(touches, capsys):
    rc = main(["calibrate", "--robot", "puma560", "--data", str(touches / "t.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "scale" in err and "--fix" in err and "Traceback" not in err


def test_demo(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "paper" in out and "noise amplification index" in out
    res = json.loads((tmp_path / "RESULT.json").read_text())
    P, N = res["poses"], len(res["parameters"])
    target = 0.25 * np.sqrt((P - N) / P)
    assert abs(res["rms_after_mm"] / target - 1) < 0.2
    for f in ("touches.csv", "test.csv", "calibrated.yaml", "plane_distance.png"):
        assert (tmp_path / f).stat().st_size > 0


def test_command_help_and_usage_errors_import_no_library():
    """``planecal COMMAND --help`` and a usage error import the command's options only
    (``planecal.cli.parsers``): no numpy, scipy, matplotlib or run module (issue 25)."""
    import subprocess
    import sys

    from planecal.cli import COMMANDS
    code = ("import contextlib, io, sys\nfrom planecal.cli import COMMANDS, main\n"
            "codes = []\n"
            "for argv in [[c, '--help'] for c in COMMANDS] + [['calibrate', '--bogus']]:\n"
            "    out, err = io.StringIO(), io.StringIO()\n"
            "    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):\n"
            "        codes.append(main(argv))\n"
            "runs = [m for m in sys.modules if m.startswith('planecal.cli.')\n"
            "        and not m.startswith('planecal.cli.parsers')]\n"
            "heavy = [m for m in ('numpy', 'scipy', 'matplotlib', 'numba', 'planecal.core.model',\n"
            "                     'planecal.identification.pipeline') if m in sys.modules]\n"
            "print(codes, sorted(runs), heavy)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    assert out.strip() == f"{[0] * len(COMMANDS) + [2]} [] []", out


def test_the_command_ends_without_teardown_but_with_its_output(tmp_path):
    """The ``planecal`` script (``command``) ends at once after its run (no interpreter
    teardown): its piped stdout and stderr arrive whole, its files are written, the atexit
    handlers ran, and the exit code is the run's (0, 2 for a refused input)."""
    import subprocess
    import sys

    data = tmp_path / "t.csv"
    assert main(["simulate", "--robot", "puma560", "--grid", "4x6", "--random", "12",
                 "--seed", "1", "--out", str(data), "--quiet"]) == 0
    code = ("import atexit, os, sys\n"
            "atexit.register(lambda: open(os.environ['MARK'], 'w').write('ran'))\n"
            "from planecal.cli import command\nsys.argv[0] = 'planecal'\ncommand()\n")

    def run(*argv: str, mark: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-c", code, *argv], capture_output=True,
                              text=True, timeout=300, env={**os.environ, "MARK": mark})

    out = tmp_path / "R.json"
    ok = run("calibrate", "--robot", "puma560", "--data", str(data), "--fix", "a2",
             "--plane-noise-mm", "0.25", "--no-guard", "--out", str(out),
             mark=str(tmp_path / "ok"))
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.splitlines()[-1] == f"wrote {out}" and "decision:" in ok.stdout
    assert json.loads(out.read_text())["poses"] == 36
    assert (tmp_path / "ok").read_text() == "ran"
    bad = run("calibrate", "--robot", "puma560", "--data", str(tmp_path / "none.csv"),
              mark=str(tmp_path / "bad"))
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1, bad.stderr
    assert bad.stderr.startswith("planecal: error:") and (tmp_path / "bad").exists()
