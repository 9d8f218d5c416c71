"""The layers of src/sprayarm (ARCHITECTURE.md): a package imports only the layers below
it, so no arrow runs back up and there is no circle. Drawn from the imports of every
module (also those inside functions)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1] / "src" / "sprayarm"

#: package -> the packages it may import (the top-level modules errors, units, _validate
#: and sprayarm's own public face count as packages here)
ALLOWED: dict[str, set[str]] = {
    "errors": set(),
    "_warmup": set(),  # the compile events of this process (the standard library only)
    "_memo": set(),  # per-process memos of what every run shares (the standard library only)
    "_jit": set(),  # options of the compiled kernels (nothing)
    # a first run's second compiling process (its kernels counted; it waits in _jit's hook)
    "_parallel_compile": {"_warmup", "_jit"},
    "_validate": {"errors", "_memo"},  # the files read are a memo's dependencies
    "units": {"errors", "_validate"},
    "robot": {"errors", "_validate", "_memo", "_jit"},
    "resolve": {"errors", "_validate", "_jit", "robot"},
    "hydraulics": {"errors", "_validate", "_memo", "_jit", "robot"},
    "tunnel": {"errors", "_validate", "_jit", "robot"},
    "spray": {"errors", "_validate", "_jit", "robot", "tunnel"},
    "plan": {"errors", "_validate", "robot", "resolve", "tunnel", "spray"},
    "control": {"errors", "_validate", "_jit", "robot", "resolve", "hydraulics", "tunnel"},
    "machine": {"errors", "_validate", "_jit", "robot", "hydraulics"},
    "io": {"errors", "_validate", "spray"},
    "runtime": {
        "errors",
        "_validate",
        "_memo",
        "_jit",
        "units",
        "robot",
        "resolve",
        "hydraulics",
        "tunnel",
        "plan",  # the programmed mode's path (plan.paths.PathTable), the scan program
        "spray",  # the layer a live session sprays (runtime.spraying)
        "control",
        "machine",
        "io",
    },
    # the public face: __init__.py
    "sprayarm": {"errors", "robot", "resolve", "_warmup", "_parallel_compile"},
}
#: sim/ knows every domain layer and runtime/; bench/ also sim/; the CLI also bench/
ALLOWED["sim"] = set(ALLOWED)  # every layer above and the public face
ALLOWED["bench"] = ALLOWED["sim"] | {"sim"}
ALLOWED["station"] = ALLOWED["runtime"] | {"runtime", "_warmup"}  # a first run's page shows the compiles
ALLOWED["cli"] = ALLOWED["bench"] | {"bench", "station"}


def layer_of(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "sprayarm":
        return None
    return parts[1] if len(parts) > 1 else "sprayarm"


def imports(path: Path) -> set[str]:
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == "sprayarm":  # from sprayarm import _validate (a module), load_robot (the face)
                for alias in node.names:
                    found.add(f"sprayarm.{alias.name}" if alias.name in ALLOWED else "sprayarm")
            else:
                found.add(node.module)
    return found


def modules() -> list[tuple[str, Path]]:
    """(its package, the file) of every module."""
    found = []
    for path in ROOT.rglob("*.py"):
        rel = path.relative_to(ROOT)
        own = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        found.append(("sprayarm" if own == "__init__" else own, path))
    return found


def graph() -> dict[str, set[str]]:
    edges: dict[str, set[str]] = {}
    for own, path in modules():
        for module in imports(path):
            layer = layer_of(module)
            if layer is not None and layer != own:
                edges.setdefault(own, set()).add(layer)
    return edges


def test_every_package_imports_only_the_layers_below_it() -> None:
    edges = graph()
    assert set(edges) <= set(ALLOWED), f"packages without a layer: {set(edges) - set(ALLOWED)}"
    wrong = {own: sorted(used - ALLOWED[own]) for own, used in edges.items() if used - ALLOWED[own]}
    assert not wrong, f"imports that run back up or sideways: {wrong}"


def test_the_layers_have_no_circle() -> None:
    edges = graph()
    state: dict[str, int] = {}

    def visit(node: str, trail: list[str]) -> None:
        state[node] = 1
        for nxt in edges.get(node, ()):
            assert state.get(nxt) != 1, f"circle: {' -> '.join([*trail, node, nxt])}"
            if nxt not in state:
                visit(nxt, [*trail, node])
        state[node] = 2

    for node in list(edges):
        if node not in state:
            visit(node, [])


def test_no_private_name_crosses_a_package() -> None:
    """`from sprayarm.x.y import _name` only within package x."""
    crossing = []
    for own, path in modules():
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("sprayarm."):
                target = node.module.split(".")[1]
                private = [
                    a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")
                ]
                if private and target != own:
                    crossing.append(f"{path.relative_to(ROOT)}: {node.module} {private}")
    assert not crossing, crossing
