"""Ctrl-C in a training run: held back while a cycle's files are written, and answered with
the command that resumes the run from its last checkpoint."""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from pathlib import Path

from recipes.config import Config, default_out_dir
from recipes.run_folder import CHECKPOINT_FILE
from torchrl_herdt.checkpoint import load_checkpoint


@contextlib.contextmanager
def interrupts_deferred():
    """Holds back Ctrl-C (SIGINT) inside the block and raises it after: a checkpoint is never
    left half-written. Outside the main thread (signals go to it alone) it does nothing."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []
    previous = signal.signal(signal.SIGINT, lambda *_: received.append(True))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if received:
        raise KeyboardInterrupt


def caused_by_interrupt(err: BaseException | None) -> bool:
    """Ctrl-C, or an error raised while handling it (library context managers may turn a
    KeyboardInterrupt into another exception on their way out)."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def report_interrupt(cfg: Config, argv: list[str]) -> None:
    """What Ctrl-C left: the last completed cycle's checkpoint and how to resume from it."""
    out_dir = Path(cfg.out_dir or default_out_dir(cfg))
    if not (out_dir / CHECKPOINT_FILE).is_file():
        print(f"\ninterrupted before the first cycle completed: {out_dir} has nothing to resume yet.", file=sys.stderr)
        return
    cycle = load_checkpoint(out_dir / CHECKPOINT_FILE)["cycle"]
    args = [a for a in argv if not a.startswith(("resume=", "out_dir="))] + [f"out_dir={out_dir}", "resume=true"]
    print(
        f"\ninterrupted: the unfinished cycle is discarded, {out_dir} keeps the checkpoint of cycle {cycle}. "
        f"Resume with:\n  python recipes/train.py {' '.join(args)}",
        file=sys.stderr,
    )
