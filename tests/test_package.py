"""The package's public surface: re-exports, and importability without MuJoCo."""
import subprocess
import sys
import textwrap

import torchrl_herdt


def test_public_names_resolve():
    for name in torchrl_herdt.__all__:
        assert getattr(torchrl_herdt, name) is not None, name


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
