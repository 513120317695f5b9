"""Writing files so that readers see either the old file or the whole new one (results,
manifests, shards, films, figures)."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import cv2
import numpy as np


# --- atomic writes ------------------------------------------------------------------------
def unwritable_ancestor(path: Path) -> Path | None:
    """The nearest existing folder above ``path`` when it cannot take new files (a file, or a
    folder without write permission); ``None`` when ``path`` can be made there."""
    parent = next(folder for folder in path.absolute().parents if folder.exists())
    return None if parent.is_dir() and os.access(parent, os.W_OK) else parent


def check_writable(path: str | Path, option: str) -> None:
    """Refuse, before any work, an output file that cannot be written: a folder, or one
    below a file or an unwritable folder."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{option} {path} is a folder; name the file to write")
    if (parent := unwritable_ancestor(path)) is not None:
        raise ValueError(f"{option} {path} cannot be written: {parent} is not a writable folder")


def _new_file_mode() -> int:
    """The mode ``open()`` would give a new file (0666 less the umask), for the temporary file."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _atomic_write(path: Path, write: Callable[[BinaryIO], None], sync: bool) -> None:
    """Write through ``write`` to a temporary file beside ``path``, then rename it over ``path``.

    Readers see either the old file or the whole new one. ``mkstemp`` creates its file 0600;
    the file gets the mode a plain ``open()`` would give it, so results stay readable to others.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, _new_file_mode())
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            if sync:
                handle.flush()
                os.fsync(handle.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so readers see either the old file or the whole new one."""
    _atomic_write(path, lambda handle: handle.write(data), sync=True)


def atomic_write_json(path: Path, payload: Any) -> None:
    atomic_write_bytes(path, (json.dumps(payload, indent=2, sort_keys=True) + "\n").encode())


def atomic_save_npz(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Save arrays to an uncompressed ``.npz`` atomically (used for per-demo shards)."""
    _atomic_write(path, lambda handle: np.savez(handle, **arrays), sync=False)


def atomic_save_npy(path: Path, array: np.ndarray) -> None:
    """Save one array to ``.npy`` atomically, under a temporary name of its own (two runs may
    cache the same features at once)."""
    _atomic_write(path, lambda handle: np.save(handle, array, allow_pickle=False), sync=False)


def write_png(path: str | Path, image_rgb: np.ndarray) -> None:
    """Encode and write an RGB image atomically."""
    ok, encoded = cv2.imencode(".png", np.ascontiguousarray(image_rgb[:, :, ::-1]))
    if not ok:
        raise RuntimeError(f"could not encode {path} as PNG")
    atomic_write_bytes(Path(path), encoded.tobytes())
