"""The shell blocks of README.md and docs/tutorial.md run as written.

Every ```sh block is a command a reader can paste: here it runs under ``bash`` with ``set
-euo pipefail``, with the directory of the ``planecal`` script next to ``sys.executable``
(the venv's bin) first on ``PATH``, a bound on its CPU time (``cpubound``: never on wall
time, so that a loaded machine cannot fail it), and must exit 0. Blocks that are not meant
to run are fenced ```text (commands that need your own data, ``make``, ``pip``) or
```yaml (file contents) in the docs themselves, visibly.

- README.md: its blocks are independent; each runs in a fresh temporary directory
  ``<tmp>/work`` next to a link ``<tmp>/shared`` to the repository's ``../shared``, so that a
  block with the real data (``D=../shared/data/motoman``, written for the repository root)
  finds it. Without ``../shared/data/motoman`` next to the repository, such a block is
  skipped with the reason.
- docs/tutorial.md: one walk-through; its blocks run in order in one shell (one script) in
  one fresh temporary directory (the tutorial's first block makes and enters ``tut``).

All of them are started at once (``started``, module scope) and each test waits for its own,
so that the docs cost the wall time of the longest script, not the sum, on several cores.

SUBSTITUTIONS maps a slow option in a block to a small one, so that ``make test`` stays
within about a minute; the ``slow`` test runs the README blocks with no substitution.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

import cpubound

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
REAL_DATA = SHARED / "data" / "motoman"
BIN = Path(sys.executable).parent
CPU_LIMIT_S = 300
"""CPU seconds one docs script (its whole process tree) may use: a hang bound."""

SUBSTITUTIONS: tuple[tuple[str, str, str], ...] = (
    ("planecal montecarlo --trials 500", "planecal montecarlo --trials 20",
     "the README's 500 PUMA trials take about a minute on 2 cores; 20 run the same code"),
    ("planecal paper --out paper_out", "planecal paper --quick --out paper_out",
     "the full reproduction (10 runs, 'less than 2 min') is the slow test's; --quick runs "
     "every part of it on fewer runs"),
)
"""(text in the block, its replacement, why): the only changes made to a block."""

_FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```", re.S | re.M)


def blocks(doc: str, lang: str = "sh") -> list[tuple[int, str]]:
    """(line number, text) of every ```lang block of ``doc`` (a path below the repo)."""
    text = (REPO / doc).read_text(encoding="utf-8")
    return [(text.count("\n", 0, m.start()) + 1, m.group(2))
            for m in _FENCE.finditer(text) if m.group(1) == lang]


def substitute(script: str) -> str:
    for old, new, _ in SUBSTITUTIONS:
        script = script.replace(old, new)
    return script


def _env() -> dict[str, str]:
    if not (BIN / "planecal").exists():
        pytest.skip(f"no planecal script next to {sys.executable} (install the package)")
    env = dict(os.environ)
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    # the package under test, also when the venv's planecal was installed from elsewhere
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "src"),
                                                      env.get("PYTHONPATH")]))
    env["MPLBACKEND"] = "Agg"
    return env


def run_bash(script: str, cwd: Path) -> cpubound.Completed:
    return cpubound.run(["bash", "-c", "set -euo pipefail\n" + script], cwd=cwd,
                        env=_env(), text=True, cpu_limit=CPU_LIMIT_S)


def _check(res: subprocess.CompletedProcess | cpubound.Completed, where: str) -> None:
    killed = getattr(res, "killed", None)
    assert killed is None and res.returncode == 0, (
        f"{where}: {killed or f'exit {res.returncode}'}\n--- stdout (end)\n"
        f"{res.stdout[-3000:]!s}\n--- stderr (end)\n{res.stderr[-3000:]!s}")


@dataclass
class Job:
    """A docs script running in the background (``Popen``), its output in files."""

    proc: subprocess.Popen
    cwd: Path
    out: Path
    err: Path

    def result(self) -> subprocess.CompletedProcess:
        w = cpubound.wait(self.proc, cpu_limit=CPU_LIMIT_S, group=True)
        if w.killed:
            pytest.fail(f"killed: {w.killed}\n{self.err.read_text()[-3000:]}")
        return subprocess.CompletedProcess(self.proc.args, self.proc.returncode,
                                           self.out.read_text(), self.err.read_text())


def start_bash(script: str, cwd: Path) -> Job:
    out, err = cwd.parent / f"{cwd.name}.stdout", cwd.parent / f"{cwd.name}.stderr"
    with out.open("w") as fo, err.open("w") as fe:
        proc = subprocess.Popen(["bash", "-c", "set -euo pipefail\n" + script], cwd=cwd,
                                env=_env(), stdout=fo, stderr=fe, text=True,
                                start_new_session=True,
                                preexec_fn=lambda: cpubound.cpu_rlimit(CPU_LIMIT_S))
    return Job(proc=proc, cwd=cwd, out=out, err=err)


README_BLOCKS = blocks("README.md")


def _needs_missing_data(text: str) -> bool:
    return "../shared/data/motoman" in text and not REAL_DATA.is_dir()


def _readme_dir(base: Path) -> Path:
    base.mkdir(parents=True)
    work = base / "work"
    work.mkdir()
    if SHARED.is_dir():
        (base / "shared").symlink_to(SHARED, target_is_directory=True)
    return work


def _tutorial_script() -> str:
    return "\n".join(f'echo "### docs/tutorial.md:{ln}"\n{substitute(t)}'
                     for ln, t in blocks("docs/tutorial.md"))


@pytest.fixture(scope="module")
def started(tmp_path_factory: pytest.TempPathFactory):
    """Every README block and the tutorial, started at once: {key: Job}."""
    _env()  # skips the module's runs when there is no planecal script
    root = tmp_path_factory.mktemp("docs")
    jobs: dict[str, Job] = {}
    for line, text in README_BLOCKS:
        if not _needs_missing_data(text):
            jobs[f"README.md:{line}"] = start_bash(substitute(text),
                                                   _readme_dir(root / f"readme{line}"))
    tut = root / "tutorial"
    tut.mkdir()
    jobs["tutorial"] = start_bash(_tutorial_script(), tut)
    yield jobs
    for job in jobs.values():
        if job.proc.poll() is None:
            cpubound.kill_tree(job.proc.pid, True)
            job.proc.wait()


@pytest.mark.parametrize(("line", "text"), README_BLOCKS,
                         ids=[f"README.md:{ln}" for ln, _ in README_BLOCKS])
def test_readme_block_runs(started: dict[str, Job], line: int, text: str) -> None:
    if _needs_missing_data(text):
        pytest.skip(f"README.md:{line} needs the real data {REAL_DATA}, which is not there")
    _check(started[f"README.md:{line}"].result(), f"README.md:{line}")


@pytest.mark.slow
@pytest.mark.parametrize(("line", "text"),
                         [b for b in README_BLOCKS if substitute(b[1]) != b[1]],
                         ids=[f"README.md:{ln}" for ln, t in README_BLOCKS
                              if substitute(t) != t])
def test_readme_block_runs_unsubstituted(tmp_path: Path, line: int, text: str) -> None:
    if _needs_missing_data(text):
        pytest.skip(f"README.md:{line} needs the real data {REAL_DATA}, which is not there")
    _check(run_bash(text, _readme_dir(tmp_path / "b")), f"README.md:{line}")


def test_tutorial_runs(started: dict[str, Job]) -> None:
    assert len(blocks("docs/tutorial.md")) >= 8
    job = started["tutorial"]
    res = job.result()
    _check(res, "docs/tutorial.md (the last '###' line in stdout is the failing block)")
    tut = job.cwd / "tut"
    for name in ("plan.csv", "plan.json", "run1.csv", "result.json", "result_fixed.json",
                 "calibrated.yaml", "calibrated.urdf", "ur5_touches.script",
                 "ur5_calibration.yaml", "report", "posestudy/posestudy.csv", "mc.json"):
        assert (tut / name).exists(), name
    assert "joint4.d = 302.7 mm (given)" in res.stdout
    assert "refused, as it should be" in res.stdout
    # section 10: modified DH end to end
    for name in ("lrmate_plan.csv", "lrmate_result.json", "lrmate_calibrated.yaml"):
        assert (tut / name).exists(), name
    assert "your DH table (modified_dh" in res.stdout and "not determined" in res.stdout
    assert "convention: modified_dh" in (tut / "lrmate_calibrated.yaml").read_text()
    base = re.search(r"in its own base frame \(no fit\): A ([\d.]+) mm, B ([\d.]+) mm",
                     res.stdout)
    assert base and float(base.group(2)) < float(base.group(1)), res.stdout[-2000:]


@pytest.mark.parametrize("doc", ["README.md", "docs/tutorial.md"])
def test_docs_mark_what_does_not_run(doc: str) -> None:
    """Every fence names its language, and no ```sh block holds make, pip or a '...'."""
    text = (REPO / doc).read_text(encoding="utf-8")
    fences = re.findall(r"^```(\w*)", text, re.M)
    assert len(fences) % 2 == 0
    openers = fences[0::2]
    layout = [k for k, lang in enumerate(openers) if not lang]
    assert len(layout) <= 1, f"{doc}: fences without a language: {len(layout)}"  # Layout
    for line, block in blocks(doc):
        for cmd in block.splitlines():
            assert not re.match(r"\s*(make|pip|\$ )\b", cmd), f"{doc}:{line}: {cmd}"
            assert "..." not in cmd, f"{doc}:{line}: {cmd}"


def test_readme_links_the_tutorial() -> None:
    assert "(docs/tutorial.md)" in (REPO / "README.md").read_text(encoding="utf-8")


def test_substitutions_all_apply() -> None:
    """Each substitution still matches a README or tutorial block (no stale entries)."""
    texts = [t for doc in ("README.md", "docs/tutorial.md") for _, t in blocks(doc)]
    for old, _, why in SUBSTITUTIONS:
        assert any(old in t for t in texts), (old, why)


README_PYTHON = blocks("README.md", "python")


@pytest.mark.parametrize(("line", "text"), README_PYTHON,
                         ids=[f"README.md:{ln}" for ln, _ in README_PYTHON])
def test_readme_python_block_runs(tmp_path: Path, line: int, text: str) -> None:
    """The README's Python API block runs as written (``import planecal`` and its top-level
    names, issue 22 item 6) in a README directory, and gives a RESULT.json document."""
    if _needs_missing_data(text):
        pytest.skip(f"README.md:{line} needs the real data {REAL_DATA}, which is not there")
    check = ("\nimport json\nassert isinstance(planecal.calibrate, type(planecal.load_robot))"
             "\nprint('RESULT keys', len(json.loads(json.dumps(record))))\n")
    res = cpubound.run([sys.executable, "-c", text + check], cwd=_readme_dir(tmp_path / "py"),
                       env=_env(), text=True, cpu_limit=CPU_LIMIT_S)
    _check(res, f"README.md:{line} (python)")
    assert "RESULT keys" in res.stdout


def test_readme_python_api_needs_no_deep_import() -> None:
    assert README_PYTHON, "README.md has no ```python block"
    text = "\n".join(t for _, t in README_PYTHON)
    assert "import planecal\n" in text and "from planecal." not in text
