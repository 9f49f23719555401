"""The package's architecture, checked: layers, no import cycles, imports at module top.

The layers, bottom to top: errors < core < robot < data < identification < design <
studies < output < cli. A module may import only from its own layer or a lower one (cli
may import anything; nothing but cli imports cli). The module import graph (imports at any
level, including inside functions) has no cycles. Imports inside functions are only for
optional or slow third-party dependencies, and each says why in a comment on the same line
or the line above.
"""

from __future__ import annotations

import ast
import sys
from dataclasses import dataclass
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parents[1] / "src" / "planecal"

LAYERS = ("errors", "core", "robot", "data", "identification", "design", "studies",
          "output", "cli")
# modules directly under planecal/ that are not subpackages: the package root sits with
# errors at the bottom (it only re-exports errors and the lazy Model)
TOP_LEVEL = {"planecal": "errors", "planecal.errors": "errors"}
# the lazy ``planecal.Model`` (planecal/__init__.py): importing the package, e.g. for the
# CLI, stays numpy-free; the one import of a higher layer, inside a function, allowed.
# The optional numba kernel: importing it imports numba (~0.4 s) and compiles or loads the
# kernels, so kinematics imports it at its first call on that kernel.
# The CLI's main() runs every command in an output set (planecal.data.io, numpy): imported
# when a command runs (its module has already loaded it), so 'planecal --help' stays light.
# The top-level API (``planecal.calibrate``, ``load_robot``, ...) is lazy the same way: its
# imports are in ``if TYPE_CHECKING:`` (for type checkers) and importlib at first use.
ALLOWED = {("planecal", "planecal.core.model"),
           ("planecal.core.kinematics", "planecal.core._numba_kernel"),
           ("planecal.cli", "planecal.data.io"),
           *(("planecal", m) for m in ("planecal.data.io", "planecal.identification.accuracy",
                                       "planecal.identification.pipeline",
                                       "planecal.identification.stages",
                                       "planecal.output.htmlreport",
                                       "planecal.output.report"))}


@dataclass(frozen=True)
class Import:
    importer: str  # dotted module name
    target: str  # dotted module name imported (a planecal module, or a top-level package)
    line: int
    in_function: bool
    commented: bool  # a comment on the same line or the line above


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(PACKAGE_DIR.rglob("*.py"))}


def layer(module: str) -> str:
    if module in TOP_LEVEL:
        return TOP_LEVEL[module]
    return module.split(".")[1]


def _resolve(node: ast.ImportFrom, importer: str, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = importer.split(".")
    if not is_package:
        base = base[:-1]
    base = base[: len(base) - (node.level - 1)]
    return ".".join(base + ([node.module] if node.module else []))


def _targets(node: ast.Import | ast.ImportFrom, importer: str, is_package: bool,
             known: set[str]) -> list[str]:
    """The modules an import statement loads (``from pkg import mod`` counts as ``pkg.mod``)."""
    if isinstance(node, ast.Import):
        return [alias.name for alias in node.names]
    base = _resolve(node, importer, is_package)
    out = []
    for alias in node.names:
        sub = f"{base}.{alias.name}"
        out.append(sub if sub in known else base)
    return out


def _has_comment(lines: list[str], node: ast.stmt) -> bool:
    same = lines[node.lineno - 1]
    above = lines[node.lineno - 2] if node.lineno >= 2 else ""
    end = lines[(node.end_lineno or node.lineno) - 1]
    return "#" in same or "#" in end or above.strip().startswith("#")


def imports() -> list[Import]:
    mods = modules()
    known = set(mods)
    found = []
    for name, path in mods.items():
        source = path.read_text()
        lines = source.splitlines()
        tree = ast.parse(source, filename=str(path))
        is_package = path.name == "__init__.py"

        def visit(node: ast.AST, in_function: bool, name=name, lines=lines,
                  is_package=is_package) -> None:
            for child in ast.iter_child_nodes(node):
                if isinstance(child, ast.Import | ast.ImportFrom):
                    for target in _targets(child, name, is_package, known):
                        found.append(Import(name, target, child.lineno, in_function,
                                            _has_comment(lines, child)))
                inside = in_function or isinstance(
                    child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda)
                visit(child, inside)

        visit(tree, False)
    return found


def _internal(target: str) -> bool:
    return target == "planecal" or target.startswith("planecal.")


def _where(imp: Import) -> str:
    path = modules()[imp.importer].relative_to(PACKAGE_DIR.parents[1])
    return f"{path}:{imp.line}"


def layer_violations() -> list[str]:
    out = []
    for imp in imports():
        if not _internal(imp.target) or imp.target not in modules():
            continue
        src, dst = layer(imp.importer), layer(imp.target)
        if src == "cli" or (imp.importer, imp.target) in ALLOWED:
            continue
        if LAYERS.index(dst) > LAYERS.index(src):
            out.append(f"{_where(imp)}: {imp.importer} (layer {src}) imports {imp.target} "
                       f"(higher layer {dst})")
    return _unique(out)


def _unique(lines: list[str]) -> list[str]:
    return list(dict.fromkeys(lines))


def import_graph() -> dict[str, set[str]]:
    mods = modules()
    graph: dict[str, set[str]] = {m: set() for m in mods}
    for imp in imports():
        if _internal(imp.target) and imp.target in mods and imp.target != imp.importer:
            graph[imp.importer].add(imp.target)
    # importing planecal.a.b first imports its packages planecal and planecal.a; those
    # __init__ modules are edges too, but they import nothing below them here, so leave
    # them out of the cycle search
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def connect(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return out


def function_level_problems() -> list[str]:
    out = []
    for imp in imports():
        if not imp.in_function:
            continue
        if _internal(imp.target):
            if (imp.importer, imp.target) in ALLOWED:
                continue
            out.append(f"{_where(imp)}: {imp.importer} imports {imp.target} inside a "
                       "function; import it at module top (if that makes a cycle, move the "
                       "shared code to the lower module or a new one)")
        elif not imp.commented:
            out.append(f"{_where(imp)}: {imp.importer} imports {imp.target} inside a "
                       "function without a comment saying why (e.g. '# optional "
                       "dependency'); import it at module top or add the comment")
    return _unique(out)


def test_every_module_has_a_layer():
    unknown = [m for m in modules() if layer(m) not in LAYERS]
    assert not unknown, f"modules outside every layer {LAYERS}: {unknown}"


def test_no_module_imports_a_higher_layer():
    problems = layer_violations()
    assert not problems, ("layer order " + " < ".join(LAYERS) + " broken:\n"
                          + "\n".join(problems))


def test_the_import_graph_has_no_cycles():
    found = cycles(import_graph())
    assert not found, "import cycles (each a group of modules importing each other):\n" + \
        "\n".join(" <-> ".join(c) for c in found)


def test_function_level_imports_are_only_commented_third_party():
    problems = function_level_problems()
    assert not problems, "function-level imports:\n" + "\n".join(problems)


def test_the_checker_sees_imports_inside_functions():
    found = imports()
    assert any(i.in_function for i in found)
    assert any(i.importer == "planecal.cli" and i.target == "planecal.errors" for i in found)


def test_the_checker_catches_each_kind_of_problem(tmp_path, monkeypatch):
    pkg = tmp_path / "planecal"
    files = {
        "__init__.py": "",
        "errors.py": "",
        "core/__init__.py": "",
        "core/a.py": "from planecal.studies import b\n",  # core imports a higher layer
        "studies/__init__.py": "",
        "studies/b.py": "def f():\n    from planecal.core import a\n",  # cycle, in a function
        "output/__init__.py": "",
        "output/c.py": "def g():\n    import yaml\n\n\ndef h():\n"
                       "    # optional dependency\n    import yourdfpy\n",
    }
    for name, text in files.items():
        (pkg / name).parent.mkdir(parents=True, exist_ok=True)
        (pkg / name).write_text(text)
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE_DIR", pkg)
    layers = layer_violations()
    assert len(layers) == 1
    assert "planecal.core.a (layer core) imports planecal.studies.b" in layers[0]
    assert cycles(import_graph()) == [["planecal.core.a", "planecal.studies.b"]]
    funcs = function_level_problems()
    assert len(funcs) == 2, funcs
    assert "planecal.studies.b imports planecal.core.a inside a function" in funcs[1]
    assert "imports yaml inside a function without a comment" in funcs[0]


def test_cycle_finder_finds_a_cycle():
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b"}, "b": set()}) == []


if __name__ == "__main__":
    for line in layer_violations():
        print("LAYER", line)
    for c in cycles(import_graph()):
        print("CYCLE", " <-> ".join(c))
    for line in function_level_problems():
        print("FUNC", line)
