"""Where the project's configs live, and ``--config`` values that name them from any directory.

The configs ship with the package (``configs/`` beside ``lit_attention/`` in the checkout and
in site-packages alike), so ``--config attention_coord_32x24`` works wherever a fit starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"
BASE_CONFIG = CONFIG_DIR / "base.yaml"


def shipped_config(value: str) -> str:
    """A ``--config`` value as given where it names a file, else the project's config it names
    from any directory (``attention_coord_32x24``, ``meta/dsae.yaml``, ``configs/X.yaml``)."""
    if Path(value).exists():
        return value
    candidates = [CONFIG_DIR / value, CONFIG_DIR / f"{value}.yaml", CONFIG_DIR.parent / value]
    return str(next((c for c in candidates if c.is_file()), value))


def with_shipped_configs(args: Sequence[str]) -> list[str]:
    """``args`` with each ``--config`` value resolved by :func:`shipped_config`."""
    resolved = list(args)
    for index, arg in enumerate(resolved):
        if arg.startswith("--config="):
            resolved[index] = "--config=" + shipped_config(arg.split("=", 1)[1])
        elif index and resolved[index - 1] == "--config":
            resolved[index] = shipped_config(arg)
    return resolved
