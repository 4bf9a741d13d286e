"""The package's layers (tsgyro_rt.LAYERS): no upward import, no import cycle, a public API."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

import tsgyro_rt

PKG = Path(tsgyro_rt.__file__).resolve().parent


def _type_checking_blocks(tree: ast.AST) -> set[int]:
    """ids of the statements under ``if TYPE_CHECKING:`` (they do not count)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and ((isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
                                         or (isinstance(node.test, ast.Attribute)
                                             and node.test.attr == "TYPE_CHECKING")):
            for sub in node.body:
                skip |= {id(n) for n in ast.walk(sub)}
    return skip


def package_imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import of a sibling module in a file, at any depth (functions too)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip = _type_checking_blocks(tree)
    out = []
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                out.append((node.lineno, node.module.split(".")[0]))
            elif node.level == 1:  # from . import x, y
                out += [(node.lineno, a.name) for a in node.names if a.name != "__version__"]
            elif node.module and node.module.split(".")[0] == "tsgyro_rt" and node.level == 0:
                rest = node.module.split(".")[1:]
                out += ([(node.lineno, rest[0])] if rest else
                        [(node.lineno, a.name) for a in node.names if a.name != "__version__"])
        elif isinstance(node, ast.Import):
            for a in node.names:
                parts = a.name.split(".")
                if parts[0] == "tsgyro_rt" and len(parts) > 1:
                    out.append((node.lineno, parts[1]))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) \
                and node.func.attr == "import_module" and node.args and isinstance(node.args[0], ast.Constant):
            name = str(node.args[0].value)
            if name.startswith("tsgyro_rt."):
                out.append((node.lineno, name.split(".")[1]))
    return out


def layer_of() -> dict[str, int]:
    return {m: i for i, layer in enumerate(tsgyro_rt.LAYERS) for m in layer}


def test_every_module_has_a_layer():
    modules = {p.stem for p in PKG.glob("*.py")}
    layers = layer_of()
    assert modules - set(layers) == set(), "add the new module to tsgyro_rt.LAYERS (and the docstring's map)"
    assert set(layers) - modules == set(), "LAYERS names a module that does not exist"
    doc = tsgyro_rt.__doc__ or ""
    for i, layer in enumerate(tsgyro_rt.LAYERS[:-1]):
        line = next(x for x in doc.splitlines() if x.startswith(f"- L{i} "))
        assert line.split(": ", 1)[1].split(", ") == list(layer), f"the docstring's L{i} differs from LAYERS"


def test_no_module_imports_from_a_higher_layer():
    layers = layer_of()
    upward = []
    for path in sorted(PKG.glob("*.py")):
        me = path.stem
        for line, dep in package_imports(path):
            if dep in layers and layers[dep] > layers[me]:
                upward.append(f"{path.name}:{line}: {me} (L{layers[me]}) imports {dep} (L{layers[dep]})")
    assert not upward, "\n".join(upward)


def test_the_import_graph_has_no_cycle():
    graph = {p.stem: sorted({d for _, d in package_imports(p) if d != p.stem and (PKG / f"{d}.py").exists()})
             for p in PKG.glob("*.py")}
    graph.pop("__init__")  # the package's lazy re-exports import everything, by design (top layer)
    state: dict[str, int] = {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for d in graph.get(m, []):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(path[path.index(d):] + [d]))
            if d not in state:
                visit(d, path + [d])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])


def test_the_checker_sees_imports_inside_functions(tmp_path):
    """The parser itself: a function-level upward import and a TYPE_CHECKING one."""
    f = tmp_path / "fastmath.py"
    f.write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from .sil import SilRun\n"
                 "def g():\n    from . import sil\n    from .scenario import load_scenario\n")
    assert package_imports(f) == [(5, "sil"), (6, "scenario")]


def test_the_public_api_is_lazy_and_complete():
    code = ("import sys, tsgyro_rt as t; before = set(sys.modules); "
            "assert 'tsgyro_rt.synth' not in before and 'cvxpy' not in before, sorted(before); "
            "print(t.load_design.__module__, t.synthesize.__module__, t.Controller.__module__, "
            "t.ReferenceController.__module__, t.write_artifacts.__module__, t.run_sil.__module__, "
            "t.load_scenario.__module__)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["tsgyro_rt.design", "tsgyro_rt.synth", "tsgyro_rt.controller",
                                "tsgyro_rt.reference", "tsgyro_rt.artifacts", "tsgyro_rt.sil", "tsgyro_rt.scenario"]
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        tsgyro_rt.nope  # noqa: B018
    assert set(tsgyro_rt.__all__) <= set(dir(tsgyro_rt))
def test_every_public_module_declares_all():
    missing = []
    for path in sorted(PKG.glob("*.py")):
        if path.stem.startswith("_"):
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        names = [t.id for n in tree.body if isinstance(n, (ast.Assign, ast.AnnAssign))
                 for t in (n.targets if isinstance(n, ast.Assign) else [n.target]) if isinstance(t, ast.Name)]
        if "__all__" not in names:
            missing.append(path.name)
            continue
        import importlib

        mod = importlib.import_module(f"tsgyro_rt.{path.stem}")
        for name in mod.__all__:
            assert hasattr(mod, name), f"{path.name}: __all__ names {name!r}, which it does not define"
    assert not missing, f"modules without __all__: {missing}"


def test_design_md_shows_the_same_layer_map():
    text = (Path(__file__).resolve().parents[1] / "DESIGN.md").read_text(encoding="utf-8")
    for i, layer in enumerate(tsgyro_rt.LAYERS):
        start = text.index(f"    L{i}  ")
        end = text.find(f"    L{i + 1}  ", start)
        block = text[start:end if end > 0 else text.index("\n\n", start)]
        for m in layer:
            if m != "__init__":
                assert re.search(rf"(?<![\w.]){re.escape(m)}(?![\w])", block), f"DESIGN.md's L{i} lacks {m}"
