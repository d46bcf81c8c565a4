"""The floor plan of ``src/strasnet`` (docs/architecture.md), held by reading every import.

Packages sit in layers, low to high; a module imports only from its own package or from a lower
layer, no two files import each other (directly or round a longer loop), and no source file
grows past the size of a room. Imports are read from the source (module level and inside
functions), so a local import cannot hide a tie.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "strasnet"
# Low to high. A layer may import any layer before it.
LAYERS = ("", "robot", "render", "data", "evaluation", "models", "losses", "tasks", "inference", "train", "hydra_app",
          "report", "pipeline", "bench", "cli")
MAX_LINES = 330


def module_name(path: Path) -> str:
    rel = path.relative_to(SRC.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in sorted(SRC.rglob("*.py"))}


def imports_of(path: Path, known: set[str]) -> set[str]:
    """The strasnet modules ``path`` imports: ``from a.b import c`` counts ``a.b.c`` when that is a
    module, else ``a.b``."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in known else node.module
                     for a in node.names]
        else:
            continue
        found |= {n for n in names if n.split(".")[0] == "strasnet" and n in known}
    return found


def layer_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else ""


def graph() -> dict[str, set[str]]:
    mods = modules()
    known = set(mods)
    return {m: imports_of(p, known) - {m} for m, p in mods.items()}


def test_the_layers_cover_every_package():
    packages = {p.name for p in SRC.iterdir() if p.is_dir() and (p / "__init__.py").is_file()}
    top = {p.stem for p in SRC.glob("*.py") if p.stem not in ("__init__", "paths", "errors", "result_files", "console")}
    assert packages | top <= set(LAYERS), sorted((packages | top) - set(LAYERS))


def test_no_import_goes_up_the_floor_plan():
    rank = {name: i for i, name in enumerate(LAYERS)}
    wrong = []
    for mod, deps in graph().items():
        for dep in deps:
            low, high = layer_of(dep), layer_of(mod)
            if low != high and rank[low] > rank[high]:
                wrong.append(f"{mod} -> {dep}")
    assert not wrong, "imports against the floor plan:\n" + "\n".join(sorted(wrong))


def test_no_import_cycle_between_files():
    g = graph()
    # Package __init__ files re-export their modules; an import of a package counts as one of its
    # __init__ file only, so a module importing a sibling through the package shows up here too.
    state: dict[str, int] = {}
    cycles: list[list[str]] = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(g[node]):
            if state.get(dep) == 1:
                cycles.append(stack[stack.index(dep):] + [dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(g):
        if node not in state:
            visit(node, [])
    assert not cycles, "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def test_no_package_cycle():
    edges = {(layer_of(m), layer_of(d)) for m, deps in graph().items() for d in deps if layer_of(m) != layer_of(d)}
    both = sorted(f"{a} <-> {b}" for a, b in edges if (b, a) in edges and a < b)
    assert not both, both


@pytest.mark.parametrize("path", sorted(SRC.rglob("*.py")), ids=lambda p: str(p.relative_to(SRC)))
def test_every_room_is_small_and_says_what_it_holds(path):
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_LINES, f"{path.name}: {len(text.splitlines())} lines"
    if text.strip():
        assert ast.get_docstring(ast.parse(text)), f"{path.name} opens with no docstring"


def test_the_checker_sees_local_imports(tmp_path):
    """An import inside a function counts like one at the top (a hand-made module)."""
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from strasnet.pipeline.protocol import run_protocol\n")
    assert imports_of(f, {"strasnet.pipeline.protocol", "strasnet.pipeline"}) == {"strasnet.pipeline.protocol"}
