"""Fuzzing: malformed touch CSVs and model YAMLs end in a clean error or a valid result.

A clean error is ``InputError`` from the loaders, and exit code 2 with one line on stderr
from the CLI. Anything else (a traceback, another exception) fails the test.
"""

import tempfile
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planecal.cli import main
from planecal.core.problem import Touches
from planecal.data.io import load_model, read_touches, touches_to_csv
from planecal.data.simulate import simulate
from planecal.errors import InputError, PlanecalError
from planecal.robot.builtin import builtin_text
from planecal.studies.experiment import paper_setup

FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
TOKENS = ["", " ", "nan", "NaN", "inf", "-inf", "1e999", "abc", "0x10", "1,2", "\u0661\u0662",
          "1_0", "\x00", "q1", "q7", "#", "q\u00b2", "plane", "x", "1e-320", "--1", "+5",
          "9" * 400, "\ufeff", "\r", '"1"', "720", "-720", "3.14159", "\t1"]


@pytest.fixture(scope="module")
def base_csv() -> list[str]:
    nom = load_model("puma560")
    setup = paper_setup(nom)
    sim = simulate(setup.true, setup.plan, np.random.default_rng(4), nominal=nom)
    return touches_to_csv(Touches(theta=sim.theta_read[:60])).splitlines()


@st.composite
def mutated_lines(draw, base: list[str]) -> str:
    rows = list(base)
    for _ in range(draw(st.integers(0, 6))):
        op = draw(st.sampled_from(["cell", "drop", "dup", "insert", "header", "chars",
                                   "truncate"]))
        if not rows:
            rows.append(draw(st.sampled_from(TOKENS)))
            continue
        i = draw(st.integers(0, len(rows) - 1))
        if op == "cell":
            cells = rows[i].split(",")
            j = draw(st.integers(0, len(cells) - 1))
            cells[j] = draw(st.sampled_from(TOKENS) | st.text(max_size=8))
            rows[i] = ",".join(cells)
        elif op == "drop":
            del rows[i]
        elif op == "dup":
            rows.insert(i, rows[i])
        elif op == "insert":
            rows.insert(i, draw(st.text(max_size=30)))
        elif op == "header":
            rows[0] = ",".join(draw(st.lists(st.sampled_from(
                ["q1", "q2", "q3", "q4", "q5", "q6", "q7", "q0", "plane", "pose", "x", "y", "z",
                 "", "Q1", "q01"]), max_size=9)))
        elif op == "chars":
            k = draw(st.integers(0, max(len(rows[i]) - 1, 0)))
            rows[i] = rows[i][:k] + draw(st.text(max_size=3)) + rows[i][k + 1:]
        else:
            del rows[draw(st.integers(1, len(rows))):]
    return "\n".join(rows) + draw(st.sampled_from(["\n", "", "\r\n"]))


def _write(text: str, suffix: str) -> Path:
    d = Path(tempfile.mkdtemp(prefix="planecal_fuzz_"))
    p = d / f"in{suffix}"
    p.write_bytes(text.encode("utf-8", errors="surrogatepass"))
    return p


def test_touch_loader_fuzz(base_csv):
    @FUZZ
    @given(mutated_lines(base_csv))
    def check(text):
        p = _write(text, ".csv")
        try:
            t = read_touches(p, 6)
        except InputError as err:
            assert "\n" not in str(err)
            return
        assert t.theta.shape[1] == 6 and np.all(np.isfinite(t.theta))
        assert len(t.lines) == t.count

    check()


yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=10),
    lambda inner: st.lists(inner, max_size=8) | st.dictionaries(
        st.sampled_from(["name", "links", "joint_limits", "fixed", "frame", "d", "a", "gamma",
                         "alpha", "beta", "convention", "extra"]) | st.text(max_size=5),
        inner, max_size=6),
    max_leaves=30)


@st.composite
def model_docs(draw) -> str:
    kind = draw(st.sampled_from(["random", "mutated", "structured"]))
    if kind == "random":
        return yaml.safe_dump(draw(yaml_values))
    text = builtin_text("puma560")
    if kind == "mutated":
        for _ in range(draw(st.integers(1, 5))):
            k = draw(st.integers(0, len(text) - 1))
            text = text[:k] + draw(st.text(max_size=4)) + text[k + draw(st.integers(0, 3)):]
        return text
    doc = yaml.safe_load(text)
    row = draw(st.integers(0, len(doc["links"]) - 1))
    key = draw(st.sampled_from(["gamma", "d", "a", "alpha", "convention", "bogus"]))
    doc["links"][row][key] = draw(yaml_values)
    if draw(st.booleans()):
        doc["joint_limits"] = draw(yaml_values)
    return yaml.safe_dump(doc)


def test_model_loader_fuzz():
    @FUZZ
    @given(model_docs())
    def check(text):
        p = _write(text, ".yaml")
        try:
            m = load_model(p)
        except InputError as err:
            assert "\n" not in str(err)
            return
        assert np.all(np.isfinite(m.params))

    check()


def _cli_clean(argv, capsys) -> None:
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if rc == 2:
        lines = captured.err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("planecal: error: "), captured.err
    else:
        assert rc in (0, 1), captured.err


def test_cli_fuzz_touches(base_csv, capsys):
    @settings(FUZZ, max_examples=60)
    @given(mutated_lines(base_csv), st.sampled_from([[], ["--outliers", "report"],
                                                     ["--method", "ilm",
                                                      "--plane-noise-mm", "0.25"]]))
    def check(text, extra):
        p = _write(text, ".csv")
        _cli_clean(["calibrate", "--robot", "puma560", "--data", p, "--fix", "a2", "--quiet",
                    *extra], capsys)

    check()


def test_cli_fuzz_models(base_csv, capsys):
    data = _write("\n".join(base_csv) + "\n", ".csv")

    @settings(FUZZ, max_examples=60)
    @given(model_docs())
    def check(text):
        p = _write(text, ".yaml")
        _cli_clean(["calibrate", "--robot", p, "--data", data, "--fix", "a2", "--quiet"],
                   capsys)

    check()


def test_cli_fuzz_result_json(capsys):
    @settings(FUZZ, max_examples=40)
    @given(yaml_values)
    def check(value):
        import json

        try:
            text = json.dumps(value)
        except ValueError:
            return
        p = _write(text, ".json")
        _cli_clean(["report", p, "--quiet"], capsys)

    check()


def test_cli_fuzz_mutated_result_json(base_csv, capsys):
    """A real RESULT.json with one key replaced by a random value: a report or one line."""
    import json

    data = _write("\n".join(base_csv) + "\n", ".csv")
    res = data.parent / "RESULT.json"
    assert main(["calibrate", "--robot", "puma560", "--data", str(data), "--fix", "a2",
                 "--outliers", "report", "--plane-noise-mm", "0.25", "--out", str(res),
                 "--quiet"]) == 0
    base = json.loads(res.read_text())
    keys = sorted(base)

    @settings(FUZZ, max_examples=10)  # each valid one draws four figures (~0.5 s)
    @given(st.sampled_from(keys), yaml_values)
    def check(key, value):
        doc = dict(base)
        doc[key] = value
        try:
            text = json.dumps(doc)
        except ValueError:
            return
        p = _write(text, ".json")
        _cli_clean(["report", p, "--quiet"], capsys)

    check()


def test_library_errors_are_planecal_errors():
    assert issubclass(InputError, PlanecalError)
