"""The package's structure: one-way layers, no import cycle, every module importable on its own.

The imports are read with `ast` from the source (module level and inside functions alike), so a
lazy import inside a function is held to the same rules as a top-level one.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = "hybrid_cola"
ROOT = Path(__file__).resolve().parents[1] / PACKAGE
# Lowest first: a module may import its own layer and the layers below it, never one above.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("base", ("hybrid_cola", "hybrid_cola.types", "hybrid_cola.mathutil", "hybrid_cola.atomic_io", "hybrid_cola.folder_lock",
              "hybrid_cola.procenv", "hybrid_cola.validation")),
    ("parallel", ("hybrid_cola.parallel",)),
    ("robots", ("hybrid_cola.robots",)),
    ("controllers", ("hybrid_cola.controllers",)),
    ("sim", ("hybrid_cola.sim",)),
    ("learning", ("hybrid_cola.learning",)),
    ("registry", ("hybrid_cola.registry",)),
    ("bench", ("hybrid_cola.bench",)),
    ("viz", ("hybrid_cola.viz",)),
    ("cli", ("hybrid_cola.cli", "hybrid_cola.cli_args", "hybrid_cola.cli_train")),
)


def module_name(path: Path) -> str:
    parts = (PACKAGE, *path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


MODULES = {module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def layer_of(module: str) -> int:
    """Index in LAYERS of the longest prefix that names `module` or a package above it."""
    best, best_len = None, -1
    for index, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > best_len:
                best, best_len = index, len(prefix)
    if best is None:
        raise AssertionError(f"{module} is in no layer of tests/test_structure.py LAYERS")
    return best


def imports_of(module: str) -> set[str]:
    """The package modules `module` imports anywhere in its source (`from a import b`: a.b when
    that is a module), plus the literal names given to importlib.import_module / __import__."""
    path = MODULES[module]
    return imports_in(path.read_text(encoding="utf-8"), module, is_package=path.name == "__init__.py")


def imports_in(source: str, module: str, is_package: bool = False) -> set[str]:
    """`imports_of` of the source text of `module`."""
    tree = ast.parse(source)
    package = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            for alias in node.names:
                found.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base)
        elif isinstance(node, ast.Call):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", "")
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant):
                found.add(str(node.args[0].value))
    return {m for m in found if m == PACKAGE or m.startswith(PACKAGE + ".")} - {module}


GRAPH = {module: imports_of(module) for module in MODULES}


def test_every_module_is_in_a_layer():
    for module in MODULES:
        layer_of(module)


def test_no_module_imports_a_higher_layer():
    upward = [f"{m} ({LAYERS[layer_of(m)][0]}) imports {d} ({LAYERS[layer_of(d)][0]})"
              for m, deps in sorted(GRAPH.items()) for d in sorted(deps) if layer_of(d) > layer_of(m)]
    assert upward == []


def test_no_import_cycle():
    """Depth-first search for a back edge; the message names the cycle's modules in order."""
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []
    cycles: list[str] = []

    def visit(module: str) -> None:
        state[module] = 1
        stack.append(module)
        for dep in sorted(GRAPH.get(module, ())):
            if dep not in MODULES:
                continue
            if state.get(dep) == 1:
                cycles.append(" -> ".join(stack[stack.index(dep):] + [dep]))
            elif dep not in state:
                visit(dep)
        stack.pop()
        state[module] = 2

    for module in sorted(MODULES):
        if module not in state:
            visit(module)
    assert cycles == []


def test_the_reader_sees_imports_inside_functions_and_relative_ones():
    source = ("import numpy\n"
              "def f():\n    from hybrid_cola.bench import runner\n    import hybrid_cola.cli\n"
              "class C:\n    def g(self):\n        from . import scene\n        from .scoring import score\n"
              "        return importlib.import_module('hybrid_cola.viz.playback')\n")
    assert imports_in(source, "hybrid_cola.sim.episode") == {
        "hybrid_cola.bench.runner", "hybrid_cola.cli", "hybrid_cola.sim.scene", "hybrid_cola.sim.scoring",
        "hybrid_cola.viz.playback"}
    assert layer_of("hybrid_cola.bench.runner") > layer_of("hybrid_cola.sim.episode")
    assert layer_of("hybrid_cola.registry") > layer_of("hybrid_cola.learning.policy") > layer_of("hybrid_cola.controllers.base")


IMPORT_ALONE = """
import importlib, sys, traceback
failed = []
for name in sys.argv[1:]:
    for loaded in [m for m in sys.modules if m == "hybrid_cola" or m.startswith("hybrid_cola.")]:
        del sys.modules[loaded]
    try:
        importlib.import_module(name)
    except Exception:
        failed.append(name + ": " + traceback.format_exc(limit=-1).strip().splitlines()[-1])
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


@pytest.mark.slow
def test_each_module_imports_alone():
    """In one fresh interpreter, each package module is imported with no other package module
    loaded before it (third-party modules stay loaded, which keeps this to seconds)."""
    proc = subprocess.run([sys.executable, "-c", IMPORT_ALONE, *sorted(MODULES)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT.parent)
    assert proc.returncode == 0, proc.stdout + proc.stderr[-2000:]
