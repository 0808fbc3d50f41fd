"""The package's imports point one way along the pipeline, and nothing imports in a circle.

Every ``import uav_tl...`` in the source, inside functions too, is an edge from one module to
another. A module may import its own package, a lower layer or the shared utilities; command-line
entry points (``__main__`` modules, ``train``, ``build_library``, ``cli``) may import anything and
are imported by entry points only.

Imports sit at the top of their module. Inside a function only: in entry points (they defer heavy
imports so that ``--help`` stays fast), of the optional heavy dependencies in ``LAZY_PACKAGES``,
and in a package's lazy exports (``LAZY_EXPORTS``).
"""

from __future__ import annotations

import ast
import importlib
import inspect
import sys
from pathlib import Path

import uav_tl

PACKAGE = Path(uav_tl.__file__).resolve().parent

# the pipeline, bottom to top; a package may import the ones before it
LAYERS = [
    {
        "uav_tl",
        "registry",
        "ranges",
        "dataclass_dict",
        "atomic",
        "lock",
        "npzfile",
        "sionna_runtime",
        "lazy",
        "names",
    },  # shared utilities
    {"cities"},
    {"radio"},
    {"figures"},  # city and radio-map figures
    {"env"},
    {"agent"},
    {"training"},
    {"library"},
    {"transfer"},
    {"config"},  # the Hydra schema of the command line (uav_tl.transfer.ExperimentConfig)
    {"continual"},
    {"reproduce", "oran"},
]
ENTRY_POINTS = {"train", "build_library", "cli"}

# imports inside functions, allowed by what they import: optional heavy dependencies, imported only
# by the runs that use them (top-level package or module -> why)
LAZY_PACKAGES = {
    "sionna": "ray tracing only (extras rt, test), through uav_tl.sionna_runtime.import_sionna",
    "mitsuba": "Sionna RT's renderer, with sionna",
    "drjit": "Sionna RT's JIT, with sionna",
    "wandb": "the wandb logger backend only",
    "uvicorn": "serving the O-RAN app only",
    "markdown": "optional, not a dependency: report.html beside report.md",
    "importlib.metadata": "package version lookups, where they are reported",
}
# ... by the module they sit in: also started like an entry point (``python -m``), cheap to start
LAZY_MODULES = {"uav_tl.reproduce.worker": "one protocol run, launched as a Hydra task by the protocol"}
# ... in a package's module-level ``__getattr__`` (PEP 562): names exported lazily. (The packages that
# export through uav_tl.lazy.lazy_exports name their modules as strings, imported by importlib: no
# import statement to allow; test_lazy_exports_resolve checks their names.)
LAZY_EXPORTS = {"uav_tl.oran": "``import uav_tl.oran`` stays cheap; ORAN, ORANConfig, create_app load on use"}
# packages whose __init__ exports lazily (uav_tl.lazy), so that their typed configs load without torch
LAZY_PACKAGES_EXPORTS = ("uav_tl.env", "uav_tl.agent", "uav_tl.training", "uav_tl.radio", "uav_tl.transfer")
# ... kept inside a function because moving them up would close an import cycle:
# {module: {imported module: "import cycle: <a> -> <b>"}}
CYCLE_IMPORTS: dict[str, dict[str, str]] = {}


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports() -> dict[str, set[str]]:
    """Each module of the package and the package modules it imports (anywhere in its source,
    functions included)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        targets, tree = set(), ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):  # imports for type checkers only are not imports
            if isinstance(node, ast.If) and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING"):
                node.body = []
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            elif isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            else:
                continue
            targets |= {n for n in names if n == "uav_tl" or n.startswith("uav_tl.")}
        out[module_name(path)] = targets
    return out


def part(module: str) -> str:
    """The top-level part of the package a module belongs to (``uav_tl.env.world`` -> ``env``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "uav_tl"


def is_entry(module: str) -> bool:
    return module.endswith(".__main__") or part(module) in ENTRY_POINTS


def layer(module: str) -> int:
    for i, names in enumerate(LAYERS):
        if part(module) in names:
            return i
    raise AssertionError(f"{module} is in no layer: add its package to LAYERS or ENTRY_POINTS")


def test_every_module_is_placed():
    for module in imports():
        if not is_entry(module):
            layer(module)


def test_imports_point_down_the_pipeline():
    upward = []
    for source, targets in imports().items():
        for target in targets:
            if is_entry(target) and not is_entry(source):
                upward.append(f"{source} imports the entry point {target}")
            elif not is_entry(source) and part(source) != part(target) and layer(target) > layer(source):
                upward.append(f"{source} ({part(source)}) imports {target} ({part(target)}), a higher layer")
    assert not upward, "\n".join(sorted(upward))


def test_no_import_cycle_between_modules():
    graph = imports()
    state: dict[str, int] = {}  # 1 on the current path, 2 done
    cycles = []

    def visit(node: str, path: list[str]) -> None:
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if nxt not in graph or nxt == node or node.startswith(nxt + "."):
                continue  # a package's __init__ re-exporting its modules is not a cycle
            if state.get(nxt) == 1:
                cycles.append(" -> ".join(path[path.index(nxt) :] + [nxt]) if nxt in path else f"{node} -> {nxt}")
            elif nxt not in state:
                visit(nxt, path + [nxt])
        state[node] = 2

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    assert not cycles, "\n".join(cycles)


def test_no_private_name_crosses_a_package():
    crossing = []
    for path in sorted(PACKAGE.rglob("*.py")):
        source = module_name(path)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("uav_tl"):
                private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
                if private and part(node.module) != part(source):
                    crossing.append(f"{source} imports {', '.join(private)} from {node.module}")
    assert not crossing, "\n".join(crossing)


def test_the_checker_sees_an_upward_import(tmp_path, monkeypatch):
    """The walk is not vacuous: an env module importing training would be reported."""
    fake = tmp_path / "uav_tl"
    (fake / "env").mkdir(parents=True)
    (fake / "training").mkdir()
    (fake / "__init__.py").write_text("")
    (fake / "env" / "__init__.py").write_text("")
    (fake / "training" / "__init__.py").write_text("")
    (fake / "env" / "world.py").write_text("def f():\n    from uav_tl.training import Experiment\n")
    monkeypatch.setattr(__import__(__name__), "PACKAGE", fake)
    try:
        test_imports_point_down_the_pipeline()
    except AssertionError as err:
        assert "uav_tl.env.world (env) imports uav_tl.training (training), a higher layer" in str(err)
    else:
        raise AssertionError("an upward import went unnoticed")


def function_imports(tree: ast.Module) -> list[tuple[ast.AST, ast.stmt]]:
    """(outermost enclosing function, import) for every import statement inside a function."""
    found = []

    def visit(node: ast.AST, outer) -> None:
        for child in ast.iter_child_nodes(node):
            if outer is not None and isinstance(child, (ast.Import, ast.ImportFrom)):
                found.append((outer, child))
            is_function = isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            visit(child, child if outer is None and is_function else outer)

    visit(tree, None)
    return found


def lazy_allowed(module: str, imported: str) -> bool:
    if imported in CYCLE_IMPORTS.get(module, {}):
        return True
    return any(imported == p or imported.startswith(p + ".") for p in LAZY_PACKAGES)


def misplaced_imports() -> list[str]:
    """``file:line: import`` for every import inside a function that is not allowed there."""
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        module = module_name(path)
        if is_entry(module) or module in LAZY_MODULES:
            continue
        tree = ast.parse(path.read_text(), str(path))
        for outer, node in function_imports(tree):
            if module in LAZY_EXPORTS and outer in tree.body and getattr(outer, "name", "") == "__getattr__":
                continue
            if isinstance(node, ast.ImportFrom):
                names = [node.module if node.level == 0 and node.module else "." * node.level + (node.module or "")]
            else:
                names = [a.name for a in node.names]
            if not all(lazy_allowed(module, n) for n in names):
                where = path.relative_to(PACKAGE.parent).as_posix()
                out.append(f"{where}:{node.lineno}: {ast.unparse(node)} (in {getattr(outer, 'name', 'lambda')})")
    return out


def test_imports_sit_at_module_top():
    misplaced = misplaced_imports()
    assert not misplaced, (
        "imports inside functions: move them to the top of the module (or list an optional heavy "
        "dependency in LAZY_PACKAGES, an unbreakable cycle in CYCLE_IMPORTS):\n" + "\n".join(misplaced)
    )
    for module, cycles in CYCLE_IMPORTS.items():  # no stale exception
        for imported, reason in cycles.items():
            assert reason.startswith("import cycle: "), f"{module}: {reason!r}"
            assert imported in imports().get(module, ()), f"{module} no longer imports {imported}"


def test_the_checker_sees_an_import_inside_a_function(tmp_path, monkeypatch):
    """The walk is not vacuous: imports inside functions, methods and a __getattr__ of a package
    not in LAZY_EXPORTS are reported with file:line; entry points and optional packages are not."""
    fake = tmp_path / "uav_tl"
    (fake / "env").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "env" / "__init__.py").write_text("def __getattr__(name):\n    from uav_tl.env.world import f\n")
    (fake / "env" / "world.py").write_text(
        "import os\n"
        "\n"
        "\n"
        "def f():\n"
        "    from uav_tl.training import Experiment\n"
        "\n"
        "\n"
        "def g():\n"
        "    import sionna.rt as rt\n"
        "    from importlib.metadata import version\n"
        "\n"
        "\n"
        "class A:\n"
        "    def m(self):\n"
        "        if os:\n"
        "            import json, wandb\n"
    )
    (fake / "env" / "__main__.py").write_text("def main():\n    import torch\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    assert misplaced_imports() == [
        "uav_tl/env/__init__.py:2: from uav_tl.env.world import f (in __getattr__)",
        "uav_tl/env/world.py:5: from uav_tl.training import Experiment (in f)",
        "uav_tl/env/world.py:16: import json, wandb (in m)",
    ]
    try:
        test_imports_sit_at_module_top()
    except AssertionError as err:
        assert "uav_tl/env/world.py:5: from uav_tl.training import Experiment" in str(err)
    else:
        raise AssertionError("an import inside a function went unnoticed")


def test_lazy_exports_resolve():
    """Every name a lazily exporting package lists in ``__all__`` loads, from uav-tl's own modules,
    and ``dir()`` shows it; an unknown name is an AttributeError."""
    for name in LAZY_PACKAGES_EXPORTS:
        package = importlib.import_module(name)
        assert set(package.__all__) <= set(dir(package)), name
        for export in package.__all__:
            value = getattr(package, export)
            assert not inspect.ismodule(value), f"{name}.{export} is a module, not the name it exports"
            owner = getattr(value, "__module__", None) or name
            assert owner.startswith("uav_tl."), (name, export, owner)
        assert not hasattr(package, "not_exported"), name
