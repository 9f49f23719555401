"""io: atomic writes that survive interruption, safe YAML with line numbers, CSV details."""

import json
import os
import stat

import numpy as np
import pytest
import yaml

from planecal.cli import main
from planecal.core.model import Model
from planecal.core.problem import Touches
from planecal.data import io as pio
from planecal.data.io import (
    atomic_open,
    check_not_input,
    load_model,
    read_touches,
    sha256_of,
    write_bytes,
    write_json,
    write_text,
    write_touches,
)
from planecal.errors import InputError
from planecal.robot.builtin import builtin_doc, builtin_names, builtin_text


class _HalfThenInterrupt:
    """A file object that writes half of the first large chunk, then raises Ctrl-C."""

    def __init__(self, fh):
        self._fh = fh

    def write(self, data):
        self._fh.write(data[: len(data) // 2])
        self._fh.flush()
        raise KeyboardInterrupt

    def __getattr__(self, name):
        return getattr(self._fh, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self._fh.__exit__(*exc)


@pytest.fixture
def interrupt_writes(monkeypatch):
    real = os.fdopen
    monkeypatch.setattr(pio.os, "fdopen", lambda fd, mode="r": _HalfThenInterrupt(
        real(fd, mode)))


def leftovers(d):
    return sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp"))


def test_interrupted_write_keeps_old_file(tmp_path, interrupt_writes):
    p = tmp_path / "RESULT.json"
    p.write_text('{"old": true}\n')
    with pytest.raises(KeyboardInterrupt):
        write_json(p, {"new": list(range(1000))})
    assert p.read_text() == '{"old": true}\n'
    assert leftovers(tmp_path) == []
    with pytest.raises(KeyboardInterrupt):
        write_bytes(tmp_path / "fig.png", b"\x89PNG" * 1000)
    assert not (tmp_path / "fig.png").exists()


def test_failing_write_keeps_old_file(tmp_path):
    p = tmp_path / "a.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError), atomic_open(p) as fh:
        fh.write("half of the new")
        raise RuntimeError("boom")
    assert p.read_text() == "old"
    assert leftovers(tmp_path) == []


def test_atomic_write_keeps_permissions(tmp_path):
    p = tmp_path / "a.txt"
    write_text(p, "x")
    mode = stat.S_IMODE(p.stat().st_mode)
    umask = os.umask(0)
    os.umask(umask)
    assert mode == 0o666 & ~umask  # not mkstemp's 0600
    p.chmod(0o640)
    write_text(p, "y")
    assert stat.S_IMODE(p.stat().st_mode) == 0o640 and p.read_text() == "y"


def test_output_errors_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="is a directory"):
        write_text(tmp_path, "x")
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="cannot write"):
        write_text(tmp_path / "file" / "sub.txt", "x")


@pytest.fixture(scope="module")
def demo_files(tmp_path_factory):
    from planecal.data.simulate import simulate
    from planecal.studies.experiment import paper_setup

    d = tmp_path_factory.mktemp("io")
    nom = load_model("puma560")
    setup = paper_setup(nom)
    sim = simulate(setup.true, setup.plan, np.random.default_rng(2), nominal=nom)
    write_touches(d / "touches.csv", Touches(theta=sim.theta_read[:100]))
    return d


def test_calibrate_killed_mid_write_leaves_old_result(demo_files, tmp_path, monkeypatch,
                                                      capsys):
    """Ctrl-C while RESULT.json is written: exit 130, one line, the old RESULT.json intact."""
    out = tmp_path / "RESULT.json"
    out.write_text('{"earlier": "run"}\n')
    real = os.fdopen
    monkeypatch.setattr(pio.os, "fdopen", lambda fd, mode="r": _HalfThenInterrupt(
        real(fd, mode)))
    rc = main(["calibrate", "--robot", "puma560", "--data", str(demo_files / "touches.csv"),
               "--fix", "a2", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 130
    assert err.strip() == "planecal: interrupted; earlier outputs are left as they were"
    assert out.read_text() == '{"earlier": "run"}\n'
    assert leftovers(tmp_path) == []


def test_result_records_input_sha256(demo_files, tmp_path, capsys):
    robot = tmp_path / "robot.yaml"
    robot.write_text(builtin_text("puma560"))
    out = tmp_path / "r.json"
    data = demo_files / "touches.csv"
    assert main(["calibrate", "--robot", str(robot), "--data", str(data), "--fix", "a2",
                 "--out", str(out), "--quiet"]) == 0
    doc = json.loads(out.read_text())
    assert doc["data"] == {"path": str(data), "sha256": sha256_of(data)}
    assert doc["inputs"] == [{"role": "robot", "path": str(robot), "sha256": sha256_of(robot)}]
    import hashlib

    assert sha256_of(data) == hashlib.sha256(data.read_bytes()).hexdigest()


def test_check_not_input_sees_through_symlinks(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("q1\n1\n")
    link = tmp_path / "link.csv"
    link.symlink_to(a)
    with pytest.raises(InputError, match="this is an input file"):
        check_not_input(link, [a])
    check_not_input(tmp_path / "b.csv", [a])


# --- reading ---------------------------------------------------------------------------------
def test_csv_bom_crlf_comments(tmp_path):
    p = tmp_path / "t.csv"
    p.write_bytes("\ufeff# c\r\nq1,q2\r\n1,2\r\n\r\n3,4\r\n".encode())
    t = read_touches(p, 2)
    assert np.allclose(np.degrees(t.theta), [[1, 2], [3, 4]])
    assert t.lines == (3, 5)


def test_csv_header_needs_ascii_q_columns(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("q1,q\u00b2\n1,2\n")
    with pytest.raises(InputError, match=r":1: unknown column 'q\u00b2'"):
        read_touches(p)
    p.write_text("q1,q02\n1,2\n")
    with pytest.raises(InputError, match=r":1: unknown column 'q02'"):
        read_touches(p)


def test_yaml_errors_name_lines(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text(builtin_text("puma560").replace("a: -20.32", "a: twenty"))
    with pytest.raises(InputError, match=r"m.yaml:9: links\[3\].a: expected a number"):
        load_model(p)
    p.write_text("name: x\nlinks: [\n")
    with pytest.raises(InputError, match=r"m.yaml:3: not valid YAML"):
        load_model(p)
    p.write_text("name: 2001-13-45\nlinks: []\n")  # the date constructor raises ValueError
    with pytest.raises(InputError, match=r"m.yaml: a value cannot be read"):
        load_model(p)


def test_yaml_safe_loader_only(tmp_path):
    p = tmp_path / "m.yaml"
    p.write_text("!!python/object/apply:os.getcwd []\n")
    with pytest.raises(InputError, match="not valid YAML"):
        load_model(p)


def test_model_round_trip_still_loads(tmp_path):
    from planecal.data.io import save_model

    m = load_model("puma560")
    save_model(tmp_path / "m.yaml", m)
    m2 = load_model(tmp_path / "m.yaml")
    assert np.allclose(m.params, m2.params) and m.conventions == m2.conventions


# --- output sets: every output of a run, or none (issue 26) ---------------------------
def test_output_set_renames_together_in_order(tmp_path):
    from planecal.data.io import output_set, remove_output

    (tmp_path / "old.html").write_text("old")
    (tmp_path / "a.txt").write_text("a0")
    with output_set() as outs:
        write_text(tmp_path / "a.txt", "a1")
        remove_output(tmp_path / "old.html")
        write_text(tmp_path / "new" / "deep" / "b.txt", "b1")
        with output_set() as inner:  # a set inside a set joins it
            assert inner is outs
            write_text(tmp_path / "c.txt", "c1")
        # nothing is at its target before the end; the temporary files are beside them
        assert (tmp_path / "a.txt").read_text() == "a0"
        assert (tmp_path / "old.html").exists() and not (tmp_path / "c.txt").exists()
        assert [t.name for t in (tgt for _, tgt in outs.staged)] == [
            "a.txt", "old.html", "b.txt", "c.txt"]
    assert (tmp_path / "a.txt").read_text() == "a1"
    assert (tmp_path / "new" / "deep" / "b.txt").read_text() == "b1"
    assert (tmp_path / "c.txt").read_text() == "c1" and not (tmp_path / "old.html").exists()
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["a.txt", "b.txt", "c.txt", "deep",
                                                           "new"]


@pytest.mark.parametrize("exc", [InputError("refused late"), KeyboardInterrupt()])
def test_output_set_discards_on_error(tmp_path, exc):
    from planecal.data.io import output_set, remove_output

    (tmp_path / "a.txt").write_text("a0")
    (tmp_path / "report.html").write_text("old")
    with pytest.raises(type(exc)), output_set():
        write_text(tmp_path / "a.txt", "a1")
        remove_output(tmp_path / "report.html")
        write_json(tmp_path / "made" / "sub" / "r.json", {"x": 1})
        raise exc
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "report.html"]
    assert (tmp_path / "a.txt").read_text() == "a0"  # the earlier files unchanged


def test_output_set_commit_failure_says_what_was_written(tmp_path, monkeypatch):
    from planecal.data.io import output_set

    real = os.replace
    calls = []

    def second_fails(src, dst):
        calls.append(dst)
        if len(calls) == 2:
            raise OSError(5, "Input/output error")
        real(src, dst)

    with pytest.raises(InputError, match=r"b.txt: cannot write: Input/output error; of this "
                                         r"run's outputs, written: .*a.txt; the others are "
                                         "unchanged"):
        with output_set():
            write_text(tmp_path / "a.txt", "a")
            write_text(tmp_path / "b.txt", "b")
            write_text(tmp_path / "c.txt", "c")
            monkeypatch.setattr(os, "replace", second_fails)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # no temp file left


def test_check_writable_refuses_before_work(tmp_path):
    from planecal.data.io import check_writable

    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_writable(f / "sub" / "o.csv")
    check_writable(tmp_path / "not" / "yet" / "o.csv")  # folders below are made later


def test_an_output_of_the_run_reads_back_before_the_set_ends(tmp_path):
    """The paper's page embeds the figures it wrote in the same set (was: 'not available',
    the figures not yet at their targets)."""
    from planecal.data.io import output_set, read_output, remove_output, write_bytes

    (tmp_path / "old.png").write_bytes(b"old")
    assert read_output(tmp_path / "missing.png") is None
    with output_set():
        write_bytes(tmp_path / "f.png", b"first")
        write_bytes(tmp_path / "f.png", b"second")
        remove_output(tmp_path / "old.png")
        assert not (tmp_path / "f.png").exists()
        assert read_output(tmp_path / "f.png") == b"second"
        assert read_output(tmp_path / "old.png") is None
    assert read_output(tmp_path / "f.png") == b"second"


def test_builtin_documents_are_the_safe_load_documents():
    """The built-ins are parsed with libyaml when installed: the same documents as
    ``yaml.safe_load``, and a built-in model is the same model through load_robot."""
    for name in builtin_names():
        assert builtin_doc(name) == yaml.safe_load(builtin_text(name)), name
    robot, model = pio.load_robot("puma560"), load_model("puma560")
    assert isinstance(robot, Model) and pio.model_to_dict(robot) == pio.model_to_dict(model)
