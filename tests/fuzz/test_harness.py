"""The fuzz harness can fail on each class it checks (issue 26, item 2).

Each test plants one fault in a command (the forked child inherits the monkeypatch) and
checks that ``run_cli`` fails the run, naming the class: a CPU hang is killed at its CPU
bound, a blocked child when it has used no CPU for ``idle_seconds``, a Python warning that
reaches main() fails the run, a refusal that wrote a file fails it, and so do a leftover
temporary file, a stray stderr line and an output that does not read back.
"""

from __future__ import annotations

import time
import warnings

import pytest
from harness import run_cli, warm

import planecal.cli.simulate as simulate_cli
from planecal.data.io import TMP_MARK, write_text
from planecal.errors import InputError


@pytest.fixture(autouse=True, scope="module")
def _warm():
    warm()


def _plant(monkeypatch, fn) -> None:
    monkeypatch.setattr(simulate_cli, "run", fn)


def test_a_cpu_hang_is_killed_at_its_cpu_bound(monkeypatch, tmp_path):
    def spin(args):
        while True:
            pass

    _plant(monkeypatch, spin)
    t0 = time.process_time()
    with pytest.raises(AssertionError, match="killed: used more than 2 s of CPU time"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"],
                max_seconds=2.0)
    assert time.process_time() - t0 < 2.0  # the parent only watched


def test_a_blocked_run_is_killed_when_idle(monkeypatch, tmp_path):
    def block(args):
        time.sleep(600)  # like open() on a FIFO: no CPU at all

    _plant(monkeypatch, block)
    with pytest.raises(AssertionError, match="killed: blocked: no CPU time used for 2 s"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"],
                idle_seconds=2.0)


def test_a_python_warning_reaching_main_fails(monkeypatch, tmp_path):
    def warns(args):
        import numpy as np

        np.array([1e300]) * 1e300  # RuntimeWarning: overflow
        return 0

    _plant(monkeypatch, warns)
    with pytest.raises(AssertionError, match=r"Python warnings reached main\(\)(.|\n)*"
                                             r"RuntimeWarning: overflow"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"])


def test_a_domain_warning_line_is_legitimate(monkeypatch, tmp_path):
    def says(args):
        import sys

        print("planecal: warning: the touches are far from the plane", file=sys.stderr)
        return 0

    _plant(monkeypatch, says)
    o = run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"],
                parse_outputs=False)
    assert o.code == 0 and o.python_warnings == []


def test_a_stray_stderr_line_fails(monkeypatch, tmp_path):
    def chatter(args):
        import sys

        print("Using different parsing approach.", file=sys.stderr)
        return 0

    _plant(monkeypatch, chatter)
    with pytest.raises(AssertionError, match="not planecal's own"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"],
                parse_outputs=False)


def test_a_refusal_that_wrote_fails(monkeypatch, tmp_path):
    def writes_then_refuses(args):
        (tmp_path / "stray.txt").write_text("x")  # not through an output set
        raise InputError("refused")

    _plant(monkeypatch, writes_then_refuses)
    with pytest.raises(AssertionError, match=r"exit 2 but wrote: new \[.*stray.txt"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"])


def test_a_refusal_after_staged_outputs_writes_nothing(monkeypatch, tmp_path):
    """The output set: written, then refused -> nothing (the harness checks it)."""
    def refuses_late(args):
        write_text(tmp_path / "sub" / "a.csv", "a\n")
        write_text(tmp_path / "b.csv", "b\n")
        raise InputError("refused after writing")

    _plant(monkeypatch, refuses_late)
    o = run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"])
    assert o.code == 2 and sorted(p.name for p in tmp_path.iterdir()) == []


def test_a_leftover_temp_file_fails(monkeypatch, tmp_path):
    def leaves_temp(args):
        (tmp_path / f".o.csv{TMP_MARK}1-x").write_text("half")
        return 0

    _plant(monkeypatch, leaves_temp)
    with pytest.raises(AssertionError, match="temporary files left behind"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"],
                parse_outputs=False)


def test_an_output_that_does_not_read_back_fails(monkeypatch, tmp_path):
    def bad_csv(args):
        write_text(args.out, "q1,q2\n1,2,3\n")
        return 0

    _plant(monkeypatch, bad_csv)
    with pytest.raises(AssertionError, match="does not read back"):
        run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"])


def test_cpu_time_is_the_childs(monkeypatch, tmp_path):
    """The reported time is the child's CPU time: a 1 s sleep costs (almost) none."""
    def sleeps(args):
        time.sleep(1.0)
        with warnings.catch_warnings():
            return 0

    _plant(monkeypatch, sleeps)
    o = run_cli(["simulate", "--robot", "puma560", "--out", tmp_path / "o.csv"],
                parse_outputs=False)
    assert o.code == 0 and o.seconds < 0.5
