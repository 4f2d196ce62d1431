"""Fixtures of the recipe tests: tiny runs trained once per test process and shared by the tests
that only read a finished run's folder, or resume it."""

from __future__ import annotations

import shutil

import pytest

from tests.recipes.tiny_config import run_tiny


@pytest.fixture(scope="session")
def _shared_tiny_runs(tmp_path_factory):
    """Trains a tiny run the first time its overrides are asked for; its folder afterwards."""
    root = tmp_path_factory.mktemp("shared-runs")
    folders: dict[tuple[str, ...], object] = {}

    def folder(overrides: tuple[str, ...]):
        if overrides not in folders:
            name = f"run{len(folders)}"
            run_tiny(root, *overrides, name=name)
            folders[overrides] = root / name
        return folders[overrides]

    return folder


@pytest.fixture
def finished_run(request, tmp_path, _shared_tiny_runs):
    """``finished_run(*overrides, name="run")``: ``tmp_path / name``, a copy of the tiny run
    (``tests.recipes.tiny_config.TINY``) trained with ``overrides``, trained once per test
    process. A test may resume, damage or delete its copy; the shared run stays as it was.
    Training is slow: only a test marked ``slow`` may ask for one (the quick loop trains none)."""
    if request.node.get_closest_marker("slow") is None:
        raise AssertionError(f"{request.node.nodeid} trains a shared tiny run: mark it @pytest.mark.slow")

    def copy(*overrides: str, name: str = "run"):
        shutil.copytree(_shared_tiny_runs(tuple(overrides)), tmp_path / name)
        return tmp_path / name

    return copy
