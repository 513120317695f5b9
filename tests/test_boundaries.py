"""The dependency rules of DESIGN section 2, checked on the import statements."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FORBIDDEN = {
    "lit_attention/sim": ("torch", "lightning", "pytorch_lightning", "lit_attention.nn"),
    "lit_attention/data": ("torch", "lightning", "pytorch_lightning"),
    "lit_attention/nn": ("lightning", "pytorch_lightning", "lit_attention.sim", "datamodules"),
    "lit_attention/models": ("lit_attention.sim", "datamodules", "callbacks", "pybullet"),
    # Evaluation runs any policy: no Lightning, no training parts, no concrete model.
    "lit_attention/eval": ("lightning", "pytorch_lightning", "lit_attention.models", "datamodules",
                           "callbacks", "lit_attention.nn"),
    "callbacks": ("lit_attention.models", "datamodules", "lit_attention.nn"),
    "lit_attention/preprocess.py": ("torch", "lightning", "lit_attention.sim"),
    "lit_attention/policy.py": ("torch", "lightning"),
}  # fmt: skip


LAYERS = (
    ("lit_attention", "lit_attention.keys", "lit_attention.policy",
     "lit_attention.common", "lit_attention.common.hashing", "lit_attention.common.errors"),
    ("lit_attention.sim",),
    ("lit_attention.preprocess",),
    ("lit_attention.data",),
    ("lit_attention.common.checkpoints", "lit_attention.common.precision", "lit_attention.nn"),
    ("lit_attention.eval",),
    ("lit_attention.report",),
    ("lit_attention.rl",),
    ("lit_attention.models",),
    ("datamodules",),
    ("callbacks",),
    ("lit_attention.runs", "lit_attention.runs.evaluation", "lit_attention.runs.configs"),
    ("lit_attention.runs.training",),
    ("lit_attention.runs.study",),
    ("lit_attention.runs.grid", "lit_attention.runs.sweeps", "lit_attention.runs.dagger",
     "lit_attention.runs.plan", "lit_attention.runs.plan_run", "lit_attention.runs.robustness"),
    ("lit_attention.cli", "lit_attention.cli.parser", "lit_attention.cli.commands",
     "lit_attention.cli.evaluation_args",
     "lit_attention.__main__"),
    ("bench", "docs"),  # the scripts: they may use anything, nothing uses them
)  # fmt: skip
"""The layer order, lowest first: a module imports from its own layer or the ones below."""
LAYERED_BY_MODULE = ("lit_attention.common", "lit_attention.runs", "lit_attention.cli")
"""Packages whose modules sit in layers of their own (the rest: one layer a package)."""
PROJECT = ("lit_attention", "datamodules", "callbacks")


def _unit(module: str) -> str:
    """The layer entry a module belongs to: a package of ``lit_attention`` (a module of one
    of :data:`LAYERED_BY_MODULE`) or a top module."""
    parts = module.split(".")
    if parts[0] != "lit_attention":
        return parts[0]
    depth = 3 if ".".join(parts[:2]) in LAYERED_BY_MODULE else 2
    return ".".join(parts[:depth])


def _layer(module: str) -> int:
    unit = _unit(module)
    for index, units in enumerate(LAYERS):
        if unit in units:
            return index
    raise AssertionError(f"{module} is in no layer of LAYERS; give it one")


def _module_name(path: Path) -> str:
    name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    return name.removesuffix(".__init__")


SCRIPTS = ("bench/*.py", "docs/*.py")


def _project_files() -> list[Path]:
    """Every module of the project's packages, and the scripts under bench/ and docs/."""
    modules = [p for package in PROJECT for p in (ROOT / package).rglob("*.py")]
    return sorted(modules + [p for pattern in SCRIPTS for p in ROOT.glob(pattern)])


def _project_imports(path: Path) -> set[str]:
    """The project modules ``path`` imports (``from pkg import mod`` names the module)."""
    known = {_module_name(p) for p in _project_files()}
    return {name for name in _imports(path, with_names=True) if name in known}


def test_no_module_imports_from_a_higher_layer():
    for path in _project_files():
        source = _module_name(path)
        for target in _project_imports(path):
            assert _layer(target) <= _layer(source), (
                f"{source} (layer {_layer(source)}) imports {target} (layer {_layer(target)})"
            )


def test_every_project_import_names_a_module_that_exists():
    known = {_module_name(p) for p in _project_files()}
    for path in _project_files():
        for name in _imports(path):
            if name.split(".")[0] in PROJECT:
                assert name in known, f"{path.relative_to(ROOT)} imports {name}, which is gone"


def test_there_is_no_import_cycle():
    graph = {_module_name(p): _project_imports(p) - {_module_name(p)} for p in _project_files()}
    # a package's __init__ re-exporting its modules is not a cycle through them
    graph = {m: {t for t in ts if not m.startswith(t + ".")} for m, ts in graph.items()}
    done: set[str] = set()

    def visit(module: str, path: list[str]) -> None:
        if module in path:
            raise AssertionError(
                "import cycle: " + " -> ".join([*path[path.index(module) :], module])
            )
        if module in done:
            return
        for target in sorted(graph.get(module, ())):
            visit(target, [*path, module])
        done.add(module)

    for module in sorted(graph):
        visit(module, [])


def _imports(path: Path, with_names: bool = False) -> set[str]:
    """Modules ``path`` imports; ``with_names`` adds ``pkg.name`` for ``from pkg import name``."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level:  # would escape the name checks
            raise AssertionError(f"{path}: relative import; import the package by its name")
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            if with_names:
                names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_package_respects_import_boundaries(package):
    target = ROOT / package
    for path in [target] if target.is_file() else sorted(target.rglob("*.py")):
        for name in _imports(path):
            for banned in FORBIDDEN[package]:
                assert not (name == banned or name.startswith(banned + ".")), (
                    f"{path.relative_to(ROOT)} imports {name}"
                )


PYBULLET_MODULES = ("lit_attention/sim/bullet.py", "lit_attention/sim/bullet_arm.py")
"""The modules allowed to touch PyBullet: the renderer and the arm's physics."""


def _uses_pybullet(path: Path) -> bool:
    """Imports ``pybullet`` or ``pybullet_data``, or takes bullet's quietly imported module."""
    names = _imports(path, with_names=True)
    packages = {name.split(".")[0] for name in names}
    return bool(packages & {"pybullet", "pybullet_data"}) or (
        "lit_attention.sim.bullet.pybullet" in names
    )


def test_only_bullet_module_imports_pybullet():
    for module in PYBULLET_MODULES:
        assert _uses_pybullet(ROOT / module), f"{module} is allowed PyBullet but does not use it"
    for path in sorted((ROOT / "lit_attention").rglob("*.py")):
        if path.relative_to(ROOT).as_posix() not in PYBULLET_MODULES:
            assert not _uses_pybullet(path), path


def test_no_module_reaches_into_another_through_the_trainer():
    """Only the CLI wires modules together; the others are handed what they need."""
    reaches = ("trainer.datamodule", "trainer.lightning_module", "trainer.model")
    sources = [*ROOT.glob("lit_attention/**/*.py"), *ROOT.glob("datamodules/*.py"),
               *ROOT.glob("callbacks/*.py")]  # fmt: skip
    for path in sources:
        if path.relative_to(ROOT).parts[:2] == ("lit_attention", "cli"):
            continue
        text = path.read_text()
        for reach in reaches:
            assert reach not in text, f"{path.relative_to(ROOT)} uses {reach}"


MAX_LINES = 350  # a module longer than this is two rooms


def test_no_library_file_is_too_long():
    for path in _project_files():
        lines = len(path.read_text().splitlines())
        assert lines <= MAX_LINES, (
            f"{path.relative_to(ROOT)} has {lines} lines (at most {MAX_LINES})"
        )
