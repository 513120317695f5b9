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


def _imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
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


def test_only_bullet_module_imports_pybullet():
    for path in sorted((ROOT / "lit_attention").rglob("*.py")):
        if path.name != "bullet.py":
            assert "pybullet" not in _imports(path), path


def test_no_module_reaches_into_another_through_the_trainer():
    """Only the CLI wires modules together; the others are handed what they need."""
    reaches = ("trainer.datamodule", "trainer.lightning_module", "trainer.model")
    sources = [*ROOT.glob("lit_attention/**/*.py"), *ROOT.glob("datamodules/*.py"),
               *ROOT.glob("callbacks/*.py")]  # fmt: skip
    for path in sources:
        if path.name == "cli.py":
            continue
        text = path.read_text()
        for reach in reaches:
            assert reach not in text, f"{path.relative_to(ROOT)} uses {reach}"
