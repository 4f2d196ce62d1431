"""Atomic, pickle-free checkpoints for training runs."""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Mapping

import torch

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint"]


class CheckpointError(RuntimeError):
    """Raised when a checkpoint cannot be read or does not belong to the run resuming it."""


def save_checkpoint(path: str | os.PathLike, state: Mapping[str, Any]) -> None:
    """Writes ``state`` to ``path`` atomically: a temporary file in the same folder, then a rename.

    A process killed while saving leaves the previous checkpoint intact.

    Args:
        path (path-like): the checkpoint file.
        state (Mapping): tensors, state dicts and plain Python values (anything
            ``torch.load(weights_only=True)`` reads back).

    Examples:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "ckpt.pt")
        >>> save_checkpoint(path, {"cycle": 3, "w": torch.zeros(2)})
        >>> load_checkpoint(path)["cycle"]
        3
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(dict(state), f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: What to do with a damaged checkpoint: :func:`save_checkpoint` replaces the file in place, so
#: there is no earlier one to fall back on.
_DAMAGED_ADVICE = "no earlier checkpoint is kept to resume from: restore this file from a copy, or start the run over in another out_dir"


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Loads a checkpoint written by :func:`save_checkpoint` without unpickling arbitrary objects.

    Args:
        path (path-like): the checkpoint file.

    Raises:
        CheckpointError: the file is missing, empty, truncated, corrupt or not a checkpoint,
            naming what to do (whether it belongs to the run at hand is the caller's check:
            ``recipes/train.py`` compares configs).

    Examples:
        >>> import tempfile, os
        >>> path = os.path.join(tempfile.mkdtemp(), "ckpt.pt")
        >>> save_checkpoint(path, {"cycle": 3})
        >>> with open(path, "r+b") as f:
        ...     _ = f.truncate(100)  # a copy cut short
        >>> load_checkpoint(path)
        Traceback (most recent call last):
        ...
        torchrl_herdt.checkpoint.CheckpointError: checkpoint ... is corrupt: truncated to 100 bytes (the end of its archive is missing); ...
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}.")
    size = path.stat().st_size
    if size == 0:
        raise CheckpointError(f"checkpoint {path} is empty; {_DAMAGED_ADVICE}.")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        with open(path, "rb") as f:
            # torch.save writes a zip archive, whose index is at its end
            truncated = f.read(4) == b"PK\x03\x04" and not zipfile.is_zipfile(f)
        if truncated:
            damage = f"is corrupt: truncated to {size} bytes (the end of its archive is missing)"
        else:
            cause = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
            damage = f"is corrupt or not a torch checkpoint ({cause})"
        raise CheckpointError(f"checkpoint {path} {damage}; {_DAMAGED_ADVICE}.") from err
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(state).__name__}, expected a dict.")
    return state
