"""The package's import structure: one-way layers, no circles, no oversized files.

Walks every module's imports with ``ast`` (function-level and ``TYPE_CHECKING`` imports
included: a lazy import still couples the modules).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "pcbf_gym"

# Higher layers may import lower ones, never the reverse. Modules of one layer may
# import each other as long as no circle forms.
LAYERS: dict[str, int] = {
    "utils": 0,
    "config": 0,
    "cbf": 1,
    "robots": 1,
    "sensors": 1,
    "worlds": 1,
    "envs": 2,
    "planning": 2,
    "wrappers": 2,
    "locomotion": 2,
    "vector": 2,
    "benchmark": 3,
    "baselines": 3,
    "rl": 3,
    "deploy": 3,
    # registration names entry points as strings and imports nothing of the package
    "registration": 0,
    "__init__": 4,
}
MAX_LINES = 600


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, module: str | None = None) -> set[str]:
    """Absolute names of the ``pcbf_gym``/``agents`` modules ``path`` imports.

    ``from pkg import sub`` counts as importing the submodule ``pkg.sub`` where one
    exists (not the package's ``__init__``), ``from pkg import name`` as importing ``pkg``.
    """
    module = module or _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                source = ".".join([*base, node.module] if node.module else base)
            else:
                source = node.module or ""
            names = [
                f"{source}.{a.name}" if _is_module(f"{source}.{a.name}") else source
                for a in node.names
            ]
        else:
            continue
        out |= {n for n in names if n.split(".")[0] in ("pcbf_gym", "agents")}
    return out


def _is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(name: str, modules: dict[str, Path]) -> str:
    """The module an imported name refers to (``pcbf_gym.cbf.Vessel`` -> the package)."""
    while name not in modules and "." in name:
        name = name.rpartition(".")[0]
    return name


def _layer(module: str) -> int:
    top = module.split(".")[1] if "." in module else "__init__"
    if top not in LAYERS:
        raise AssertionError(f"{module}: subpackage {top!r} has no layer in LAYERS")
    return LAYERS[top]


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {
        m: {_resolve(n, modules) for n in _imports(p) if n.startswith("pcbf_gym")} - {m}
        for m, p in modules.items()
    }


def test_the_library_never_imports_agents():
    offenders = [
        f"{m} imports {n}"
        for m, p in _modules().items()
        for n in _imports(p)
        if n.split(".")[0] == "agents"
    ]
    assert not offenders, "pcbf_gym must not import the agents package:\n" + "\n".join(offenders)


def test_layers_import_downward_only():
    upward = []
    for module, deps in _graph().items():
        layer = _layer(module)
        for dep in deps:
            dep_layer = _layer(dep)
            if dep_layer > layer:
                upward.append(f"{module} (layer {layer}) imports {dep} (layer {dep_layer})")
    assert not upward, "imports that do not run downward:\n" + "\n".join(sorted(upward))


def test_no_import_circles():
    graph = _graph()
    # A package __init__ re-exports its submodules; a submodule importing its own
    # package's __init__ closes a circle, which the search below reports.
    cycles: list[list[str]] = []
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                cycles.append([*stack[stack.index(d) :], d])
            elif d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import circles:\n" + "\n".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("folder", ["pcbf_gym", "agents"])
def test_no_file_over_the_line_limit(folder):
    long = {
        str(p.relative_to(ROOT)): n
        for p in sorted((ROOT / folder).rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert not long, f"files over {MAX_LINES} lines: {long}"


def test_the_import_walker_sees_relative_lazy_and_package_imports(tmp_path):
    # The walker itself must find what it checks, or the tests above prove nothing.
    found = _imports(PACKAGE / "cbf" / "__init__.py")
    assert "pcbf_gym.cbf.vessel" in found
    module = tmp_path / "probe.py"
    module.write_text(
        "from pcbf_gym.robots import go2_constants\n"
        "def f():\n    from pcbf_gym.cbf import Vessel\n    import agents.performance\n"
    )
    assert _imports(module, "pcbf_gym.probe") >= {
        "pcbf_gym.robots.go2_constants",
        "pcbf_gym.cbf",
        "agents.performance",
    }
    modules = _modules()
    assert _resolve("pcbf_gym.cbf.Vessel", modules) == "pcbf_gym.cbf"
    assert _layer("pcbf_gym.wrappers.safety_filter") == 2
