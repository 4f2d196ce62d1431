"""Counting what a code path executes, for regression tests that catch a slowdown without
timing it (the update path's, the env step's)."""

from __future__ import annotations

import sys


def function_calls(fn) -> int:
    """Python and C function calls made by ``fn()``."""
    calls = 0

    def profile(frame, event, arg):
        nonlocal calls
        if event in ("call", "c_call"):
            calls += 1

    sys.setprofile(profile)
    try:
        fn()
    finally:
        sys.setprofile(None)
    return calls
