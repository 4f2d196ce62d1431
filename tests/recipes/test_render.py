"""Drawing a run's policy (``recipes/render.py``): one line and exit 2 for what the user must
fix, and the animation of a tiny run's policy, frame by frame."""

from __future__ import annotations

import sys

import numpy as np
import pytest
import yaml
from PIL import Image, ImageSequence

from recipes import render
from tests.recipes.tiny_config import run_tiny


def _one_line_exit(argv, capsys) -> str:
    with pytest.raises(SystemExit) as stop:
        render.main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert stop.value.code == 2
    assert err.startswith("render.py: ") and err.endswith("\n") and err.count("\n") == 1, err
    return err


def _gif_frames(path) -> np.ndarray:
    with Image.open(path) as gif:
        return np.stack([np.asarray(frame.convert("RGB")) for frame in ImageSequence.Iterator(gif)])


@pytest.fixture
def gl_backend(monkeypatch):
    pytest.importorskip("gymnasium_robotics")
    backend = render.find_gl_backend()
    if backend is None:
        pytest.skip(f"MuJoCo opens no offscreen GL context here (EGL or OSMesa): {render.SETUP} installs one")
    # render.py would set it for the whole process: restored after the test
    monkeypatch.setenv("MUJOCO_GL", backend)
    return backend


def test_a_folder_that_is_not_a_run_is_named_in_one_line(tmp_path, capsys):
    line = _one_line_exit([tmp_path / "nothing"], capsys)
    assert "is not a run folder" in line and "config.yaml" in line
    # the file type is checked before anything is read or played
    line = _one_line_exit([tmp_path, "--out", tmp_path / "run.avi"], capsys)
    assert ".gif or .mp4" in line


def test_a_cycle_without_a_kept_policy_names_the_cycles_the_run_keeps(tmp_path, capsys):
    (tmp_path / "config.yaml").write_text(yaml.safe_dump({"task": "FetchReach", "seed": 0}))
    line = _one_line_exit([tmp_path, "--cycle", "3"], capsys)
    assert "no policy of cycle 3" in line and "keep_policies=true" in line
    # without --cycle the last checkpoint plays; a run that has none yet points to --cycle
    assert "--cycle" in _one_line_exit([tmp_path], capsys)
    (tmp_path / "policies").mkdir()
    for cycle in (1, 2, 3, 5):  # names only: the cycle is checked before a policy is read
        (tmp_path / "policies" / f"cycle-{cycle:05d}.pt").write_bytes(b"")
    line = _one_line_exit([tmp_path, "--cycle", "4"], capsys)
    assert "no policy of cycle 4" in line and "it keeps cycles 1-3, 5" in line


def test_an_mp4_without_its_writer_names_the_install_before_playing(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # an import of it fails
    line = _one_line_exit([tmp_path / "nothing", "--out", tmp_path / "run.mp4"], capsys)
    assert "imageio-ffmpeg" in line and render.SETUP in line


@pytest.mark.slow
@pytest.mark.fetch
def test_a_fetch_policy_is_drawn_step_by_step_with_mujoco(tmp_path, gl_backend, capsys):
    _, run = run_tiny(tmp_path, "task=FetchReach", "keep_policies=true")
    out = tmp_path / "reach.gif"
    render.main([str(run), "--episodes", "1", "--steps", "8", "--size", "64", "--out", str(out)])
    assert str(out) in capsys.readouterr().out
    frames = _gif_frames(out)
    # the reset's frame and one per step, none alike (a GIF merges equal neighbours): the arm moves
    assert frames.shape == (9, 64, 64, 3)
    assert all(frame.std() > 10 for frame in frames)  # a scene, not a blank canvas
    assert all((a != b).any() for a, b in zip(frames, frames[1:]))

    # a kept policy, into the run folder; every 2nd frame and each episode's last
    first = render.render_policy(run, cycle=1, episodes=2, steps=5, every=2, size=32)
    assert first.path == run / "render-cycle-00001.gif" and first.cycle == 1
    assert first.frames == 2 * 4 and len(first.successes) == 2  # frames 0, 2, 4, 5 of each episode
    # the episodes are the same on every call (deterministic policy, the cycle's test seed)
    again = render.render_policy(run, cycle=1, episodes=2, steps=5, every=2, size=32, out=tmp_path / "again.gif")
    assert np.array_equal(_gif_frames(first.path), _gif_frames(again.path))


@pytest.mark.slow
def test_a_point_policy_is_drawn_without_gl(tmp_path):
    _, run = run_tiny(tmp_path, "task=Point2D", "keep_policies=true")
    rendering = render.render_policy(run, episodes=2, steps=10, size=96, hold=0.2)
    assert rendering.path == run / "render-cycle-00002.gif" and rendering.frames == 2 * 11
    with Image.open(rendering.path) as gif:
        # a GIF merges equal neighbours into one frame of their summed duration: the file
        # lasts its 22 frames at 25 per second (the point mass's speed), and each episode's hold
        durations = [frame.info["duration"] for frame in ImageSequence.Iterator(gif)]
    assert sum(durations) == 22 * 40 + 2 * 200
    frames = _gif_frames(rendering.path)
    assert frames.shape[1:] == (96, 96, 3) and len({frame.tobytes() for frame in frames}) > 1


@pytest.mark.slow
def test_an_mp4_holds_each_episodes_end(tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    _, run = run_tiny(tmp_path, "task=Point2D", "keep_policies=true")
    rendering = render.render_policy(run, episodes=2, steps=4, size=48, fps=10, hold=0.5, out=tmp_path / "point.mp4")
    # 5 frames per episode, then its last held for 0.5 s at 10 frames per second
    assert rendering.frames == 2 * (5 + 5)
    with imageio.get_reader(rendering.path) as reader:
        assert sum(1 for _ in reader) == rendering.frames
