"""The package's public surface: re-exports, docstring examples, importability without MuJoCo."""

import doctest
import importlib
import pkgutil
import subprocess
import sys
import textwrap

import pytest

import torchrl_herdt

MODULES = sorted(m.name for m in pkgutil.walk_packages(torchrl_herdt.__path__, "torchrl_herdt."))
# modules whose examples make a Fetch or maze env (found by running them with MuJoCo hidden):
# `pytest -m "not fetch"` runs everything else on a machine without it
_EXAMPLES_NEED_MUJOCO = {
    "torchrl_herdt.envs.fetch",
    "torchrl_herdt.envs.gym_goal_env",
    "torchrl_herdt.envs.interval_goals",
    "torchrl_herdt.envs.robotics",
}


def test_public_names_resolve_to_the_packages_own_objects():
    # an __all__ entry that names nothing, is listed twice or re-exports another library's object
    # would mislead `from torchrl_herdt import *` and the API reference
    assert len(set(torchrl_herdt.__all__)) == len(torchrl_herdt.__all__)
    missing = [name for name in torchrl_herdt.__all__ if not hasattr(torchrl_herdt, name)]
    assert not missing, f"__all__ names what the package does not define: {missing}"
    foreign = [
        name
        for name in torchrl_herdt.__all__
        if callable(obj := getattr(torchrl_herdt, name))
        and not getattr(obj, "__module__", "").startswith("torchrl_herdt")
    ]
    assert not foreign, f"__all__ re-exports objects of other libraries: {foreign}"


@pytest.mark.parametrize(
    "name", [pytest.param(m, marks=pytest.mark.fetch) if m in _EXAMPLES_NEED_MUJOCO else m for m in MODULES]
)
def test_docstring_examples_run(name):
    # every "Examples:" block is documentation a user copies: it must run as printed
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples in {name} failed"


def test_every_public_class_has_an_example():
    missing = []
    for name in torchrl_herdt.__all__:
        obj = getattr(torchrl_herdt, name)
        if isinstance(obj, type) and not issubclass(obj, Exception) and "Examples:" not in (obj.__doc__ or ""):
            missing.append(name)
    assert not missing, f"public classes without an Examples block: {missing}"


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_imports_and_runs_without_mujoco():
    code = textwrap.dedent(
        """
        import sys

        # as if not installed: import raises ImportError, importlib.util.find_spec gives None
        sys.modules["mujoco"] = sys.modules["gymnasium_robotics"] = None
        import torchrl_herdt
        env = torchrl_herdt.PointGoalEnv(2, seed=0)
        assert env.rollout(5)["next", "reward"].shape == (5, 1)
        try:
            torchrl_herdt.make_fetch_env("FetchPush")
        except ImportError as err:
            assert "pip install" in str(err), err
        else:
            raise AssertionError("make_fetch_env worked without MuJoCo")
        assert sys.modules["mujoco"] is None and sys.modules["gymnasium_robotics"] is None
        print("ok")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")


# each README example takes ~10 s alone; the bound leaves room for a 2-core machine shared with training runs
README_EXAMPLE_TIMEOUT_S = 300


@pytest.mark.slow  # seconds (a fresh interpreter, every committed figure or documented command): not the quick loop's
def test_readme_examples_run_alone(tmp_path):
    # a user pastes one README example at a time: each python block runs as printed in a fresh
    # interpreter, so a block that needs an earlier block's names (or a hung one) fails here
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", readme, flags=re.S)
    assert blocks, "the README has no python examples"
    failed = []
    for i, block in enumerate(blocks, start=1):
        try:
            out = subprocess.run(
                [sys.executable, "-c", block],
                cwd=tmp_path,
                capture_output=True,
                text=True,
                timeout=README_EXAMPLE_TIMEOUT_S,
            )
        except subprocess.TimeoutExpired:
            failed.append(f"block {i} ({block.splitlines()[0]!r}...) ran past {README_EXAMPLE_TIMEOUT_S} s")
            continue
        if out.returncode != 0:
            failed.append(f"block {i} ({block.splitlines()[0]!r}...) exited {out.returncode}:\n{out.stderr[-2000:]}")
    assert not failed, "\n\n".join(failed)
