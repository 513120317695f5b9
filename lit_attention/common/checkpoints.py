"""Reading checkpoint files safely: tensors and plain data only, one-line errors.

Every checkpoint the project opens goes through :func:`read_checkpoint`, which unpickles with
``torch.load(weights_only=True)``: a file crafted to run code when unpickled (a downloaded
checkpoint, say) is refused instead of executed.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path
from typing import Any

SUMMARY_KEY = "validation_summary"
"""A checkpoint entry: headline validation figures of the epoch it was saved at (plain
floats), printed after ``fit`` by models that have no closed-loop evaluation (the DSAE)."""


class CheckpointError(ValueError):
    """A checkpoint that is missing, unreadable or unsafe to load."""


def check_checkpoint_file(path: str | Path, option: str = "checkpoint") -> Path:
    """``path``, refused in one line naming ``option`` where it is a folder or missing
    (cheap: a command checks it before it imports the training stack)."""
    path = Path(path)
    if path.is_dir():
        found = sorted(str(p) for p in path.glob("**/*.ckpt"))[:3]
        hint = f" such as {', '.join(found)}" if found else " (it holds no .ckpt)"
        raise CheckpointError(f"{option} {path} is a directory; pass a checkpoint file{hint}")
    if not path.is_file():
        raise CheckpointError(f"{option} {path} does not exist")
    return path


def read_checkpoint(path: str | Path, option: str = "checkpoint") -> dict[str, Any]:
    """The checkpoint's dictionary, loaded onto the CPU with ``weights_only=True``; a missing
    file's error names the ``option`` that gave the path."""
    import torch  # here: checking a path must not cost torch's import

    path = check_checkpoint_file(path, option)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        if "global" in str(error).lower():  # names a function or class to import and call
            raise CheckpointError(
                f"{path} holds objects other than tensors and plain data; refused, since "
                "unpickling them could run arbitrary code"
            ) from None
        # torch's own advice here (load with weights_only=False) is what this refuses to do
        detail = [line for line in str(error).split("WeightsUnpickler error:")[-1].splitlines()
                  if line.strip()]  # fmt: skip
        raise CheckpointError(
            f"{path} is not a readable checkpoint (not a file torch.save wrote: "
            f"{detail[0].strip() if detail else type(error).__name__})"
        ) from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError) as error:
        raise _unreadable(path, error) from None
    if not isinstance(checkpoint, dict):
        raise CheckpointError(f"{path} holds a {type(checkpoint).__name__}, not a checkpoint")
    return checkpoint


def init_kwargs(checkpoint: dict[str, Any]) -> dict[str, Any]:
    """The constructor arguments a Lightning checkpoint recorded, without LightningCLI's
    private ``_class_path`` / ``_instantiator`` entries."""
    hparams = checkpoint.get("hyper_parameters", {})
    return {k: v for k, v in hparams.items() if not k.startswith("_")}


def _unreadable(path: Path, error: BaseException) -> CheckpointError:
    text = str(error).strip().splitlines()
    return CheckpointError(
        f"{path} is not a readable checkpoint ({text[0] if text else type(error).__name__})"
    )
