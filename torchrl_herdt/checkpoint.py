"""Atomic, pickle-free checkpoints for training runs."""
from __future__ import annotations

import os
import tempfile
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


def load_checkpoint(path: str | os.PathLike) -> dict[str, Any]:
    """Loads a checkpoint written by :func:`save_checkpoint` without unpickling arbitrary objects.

    Args:
        path (path-like): the checkpoint file.

    Raises:
        CheckpointError: the file is missing, corrupt or not a checkpoint (whether it belongs
            to the run at hand is the caller's check: ``recipes/train.py`` compares configs).
    """
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint at {path}.")
    if path.stat().st_size == 0:
        raise CheckpointError(f"checkpoint {path} is empty (was its write interrupted?); restore it or start a new run.")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        cause = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        raise CheckpointError(f"checkpoint {path} is corrupt or not a torch checkpoint ({cause}).") from err
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(state).__name__}, expected a dict.")
    return state
