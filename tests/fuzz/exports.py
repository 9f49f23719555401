"""The outputs a fuzzed run wrote, read back (issue 26, item 2: "exports parsed back").

``check_written(argv, outcome)`` runs after every run that exited 0 or 1 (``harness.run_cli``):
each output option of the command line whose file exists is read back with planecal's own
reader (and a URDF also with yourdfpy), and the run fails if one cannot be: an exit-0 run
must never leave a file that planecal (or the tool it is written for) cannot read.

``READERS`` maps (command, option) to a reader; a reader raises (AssertionError, or any
exception) when the file is not what the option promises. The exporters' numeric round
trip (the same numbers back) plugs in here too: add or replace a reader.
"""

from __future__ import annotations

import json
import tempfile
from collections.abc import Callable
from pathlib import Path

import yaml


def _option_values(argv: list[str], option: str) -> list[str]:
    return [argv[i + 1] for i, a in enumerate(argv[:-1]) if a == option]


def read_result(path: Path, argv: list[str]) -> None:
    from planecal.output.htmlreport import load_result

    if argv[0] == "calibrate":
        load_result(str(path))  # the report's reader: the keys a RESULT.json has
    else:
        doc = json.loads(path.read_text())
        assert isinstance(doc, dict), f"{path}: not a JSON object"


def read_model(path: Path, argv: list[str]) -> None:
    from planecal.data.io import load_robot

    load_robot(str(path))


def read_touches(path: Path, argv: list[str]) -> None:
    from planecal.data.io import read_touches as read

    t = read(str(path))
    assert t.count > 0, f"{path}: no touches"


def _urdf_links(path: Path) -> tuple[str, str]:
    """The root link and the end of the longest chain of a URDF (yourdfpy reads it)."""
    import yourdfpy

    robot = yourdfpy.URDF.load(str(path), load_meshes=False, build_scene_graph=False,
                               build_collision_scene_graph=False)
    children = {j.parent: [] for j in robot.robot.joints}
    parents = {}
    for j in robot.robot.joints:
        children.setdefault(j.parent, []).append(j.child)
        parents[j.child] = j.parent
    roots = [link.name for link in robot.robot.links if link.name not in parents]
    assert len(roots) == 1, f"{path}: {len(roots)} root links"

    def depth(link: str) -> tuple[int, str]:
        kids = children.get(link, [])
        if not kids:
            return 0, link
        d, tip = max(depth(k) for k in kids)
        return d + 1, tip

    return roots[0], depth(roots[0])[1]


def read_export(path: Path, argv: list[str]) -> None:
    from planecal.data.io import load_robot
    from planecal.robot.describe import RobotDescription

    fmt = (_option_values(argv, "--export-format") or [None])[0]
    if path.suffix == ".urdf":
        base, tip = _urdf_links(path)
        robot = (_option_values(argv, "--robot") or [""])[0]
        if robot.endswith((".yaml", ".yml")) and Path(robot).is_file():
            doc = yaml.safe_load(Path(robot).read_text())
            if isinstance(doc, dict) and "urdf" in doc:
                base = doc.get("base_link", base)
                tip = doc.get("tip_link", tip)
        with tempfile.TemporaryDirectory() as d:
            y = Path(d) / "read_back.yaml"
            y.write_text(yaml.safe_dump({"name": "read back", "frame": "base",
                                         "urdf": str(path.resolve()), "base_link": base,
                                         "tip_link": tip, "tool": [0, 0, 0]}))
            assert isinstance(load_robot(str(y)), RobotDescription)
        return
    if fmt == "ur":
        doc = yaml.safe_load(path.read_text())
        assert isinstance(doc, dict) and isinstance(doc.get("kinematics"), dict), path
        return
    assert isinstance(load_robot(str(path)), RobotDescription), f"{path}: not a description"


Reader = Callable[[Path, list[str]], None]
READERS: dict[tuple[str, str], Reader] = {
    ("calibrate", "--out"): read_result,
    ("calibrate", "--model-out"): read_model,
    ("calibrate", "--export"): read_export,
    ("simulate", "--out"): read_touches,
    ("simulate", "--true-out"): read_model,
    ("plan", "--out"): read_touches,
    ("select", "--out"): read_touches,
    ("touches-from-bag", "--out"): read_touches,
    ("observability", "--json"): read_result,
    ("montecarlo", "--json"): read_result,
    ("validate", "--json"): read_result,
    ("crosscheck", "--json"): read_result,
    ("accuracy", "--out"): read_result,
}


def check_written(argv: list[str], outcome) -> None:
    """Read back every output of ``argv`` that exists (see the module)."""
    if not argv:
        return
    for (cmd, option), reader in READERS.items():
        if argv[0] != cmd:
            continue
        for value in _option_values(argv, option):
            p = Path(value)
            if not p.is_file():
                continue
            try:
                reader(p, argv)
            except Exception as err:  # noqa: BLE001 - any failure to read back is a finding
                raise AssertionError(
                    f"planecal {' '.join(a[:80] for a in argv)}: exit {outcome.code} but "
                    f"{option} {p} does not read back: {type(err).__name__}: {err}") from err
