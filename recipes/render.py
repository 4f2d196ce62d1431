"""See a trained agent: play a run's policy for a few test episodes and write a GIF (or an MP4).

The policy is the actor of the run's last checkpoint (``checkpoint.pt``) or, with ``--cycle
N``, the policy the run kept after cycle ``N`` (``policies/cycle-NNNNN.pt``, written with
``keep_policies=true``), in the networks the run's ``config.yaml`` describes. It plays
``--episodes`` deterministic episodes on the task's own goals, one after the other in one
env; by default the first is the first episode the cycle's test played (its seed is the
test's). The frames are written to ``RUN_DIR/render-cycle-NNNNN.gif`` unless ``--out`` names
another file (``.gif``, or ``.mp4`` where imageio-ffmpeg is installed), at the simulation's
own speed.

How the frames are drawn depends on the task's env:

- a gymnasium env (the Fetch tasks, the mazes): the env is made again from its gymnasium
  spec with ``render_mode="rgb_array"`` and each frame is its ``render()``, which for MuJoCo
  draws offscreen. On a machine without a screen MuJoCo needs an EGL or OSMesa GL library
  (``bash recipes/render_setup.sh`` installs both and the MP4 writer); the backend is
  ``MUJOCO_GL`` where set, else the first of ``egl`` and ``osmesa`` that draws here;
- the pure-torch point mass (:class:`~torchrl_herdt.envs.point.PointGoalEnv`, 2-D or 3-D):
  matplotlib draws the box, the goal's success ball, the point and its trail.

A run folder that is not one, a cycle without a kept policy, a missing GL library or MP4
writer, or an env with neither renderer ends the script with one line and exit status 2.

Usage::

    python recipes/render.py benchmarks/runs/push/FetchPush-her-seed0
    python recipes/render.py RUN_DIR --cycle 40 --episodes 2 --every 2 --size 240 --zoom 1.6 --out push.gif
"""

from __future__ import annotations

import argparse
import ctypes.util
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type, step_mdp

from recipes.config import Config
from recipes.run_folder import CHECKPOINT_FILE, CONFIG_FILE, kept_cycles, policy_path, read_config
from recipes.utils import TEST_STREAM, episode_seed, make_networks
from torchrl_herdt.checkpoint import load_checkpoint
from torchrl_herdt.envs.gym_goal_env import GymGoalEnv
from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.envs.tasks import get_task

__all__ = ["RenderError", "Rendering", "check_animation_path", "find_gl_backend", "render_policy", "write_animation"]

#: what installs the GL libraries and the MP4 writer (the one command every error names)
SETUP = "bash recipes/render_setup.sh"
#: MuJoCo's offscreen GL backends, tried in this order where ``MUJOCO_GL`` is not set
GL_BACKENDS = ("egl", "osmesa")
#: frames per second of envs whose metadata names none (the point mass: 50 steps in 2 s, as Fetch)
DEFAULT_FPS = 25
# draws one frame of an empty model: a backend that passes this renders (opening a context is
# not enough: GLFW "opens" one without a display, with a warning, and the drawing then fails)
_GL_PROBE = (
    "import mujoco; model = mujoco.MjModel.from_xml_string('<mujoco/>'); renderer = mujoco.Renderer(model, 8, 8); "
    "renderer.update_scene(mujoco.MjData(model)); renderer.render(); renderer.close()"
)


class RenderError(RuntimeError):
    """Something the user fixes before a policy can be drawn; its message says what."""


@dataclass(frozen=True)
class Rendering:
    """What :func:`render_policy` wrote.

    Args:
        path (Path): the animation file.
        cycle (int): the cycle whose policy played (1-based, as ``metrics.csv``).
        successes (list of bool): each episode's success at its last step.
        frames (int): frames written (before a GIF merges identical neighbours).
    """

    path: Path
    cycle: int
    successes: list[bool]
    frames: int


# --------------------------------------------------------------------------- the policy
def load_policy(run_dir: Path, cycle: int | None) -> tuple[Config, dict, int]:
    """The run's config, the actor weights to play and their cycle.

    Raises:
        RenderError: if ``run_dir`` has no ``config.yaml``, ``cycle`` has no kept policy, or
            (without ``cycle``) the run has no checkpoint yet.
    """
    run_dir = Path(run_dir)
    if not (run_dir / CONFIG_FILE).is_file():
        raise RenderError(f"{run_dir} is not a run folder: it has no {CONFIG_FILE}.")
    cfg = read_config(run_dir)
    kept = sorted(kept_cycles(run_dir))
    kept_note = (
        f"it keeps cycles {_ranges(kept)}" if kept else "it keeps none: train or resume it with keep_policies=true"
    )
    if cycle is not None:
        if cycle not in kept:
            raise RenderError(f"{run_dir} keeps no policy of cycle {cycle} ({kept_note}).")
        return cfg, load_checkpoint(policy_path(run_dir, cycle))["weights"], cycle
    if not (run_dir / CHECKPOINT_FILE).is_file():
        raise RenderError(f"{run_dir} has no {CHECKPOINT_FILE} yet: pass --cycle N for a kept policy ({kept_note}).")
    ckpt = load_checkpoint(run_dir / CHECKPOINT_FILE)
    return cfg, ckpt["actor"], int(ckpt["cycle"])


def _ranges(cycles: list[int]) -> str:
    """``[1, 2, 3, 7]`` as ``"1-3, 7"``: a long run keeps a policy per cycle."""
    spans, start = [], None
    for i, c in enumerate(cycles):
        start = c if start is None else start
        if i + 1 == len(cycles) or cycles[i + 1] != c + 1:
            spans.append(str(c) if c == start else f"{start}-{c}")
            start = None
    return ", ".join(spans)


# --------------------------------------------------------------------------- drawing
def find_gl_backend() -> str | None:
    """The MuJoCo offscreen GL backend that draws a frame here, or ``None``.

    ``MUJOCO_GL`` where set (only that one), else the first of :data:`GL_BACKENDS` that works.
    Each is tried in a subprocess: a try binds PyOpenGL to its platform for the rest of the
    process, so a second backend could not be tried in this one.
    """
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    for backend in (requested,) if requested else GL_BACKENDS:
        # no library, no context: skip the interpreter start
        library = {"egl": "EGL", "osmesa": "OSMesa"}.get(backend)
        if library is not None and ctypes.util.find_library(library) is None:
            continue
        probe = subprocess.run(
            [sys.executable, "-c", _GL_PROBE],
            env={**os.environ, "MUJOCO_GL": backend},
            capture_output=True,
            timeout=120,
        )
        if probe.returncode == 0:
            return backend
    return None


class GymScene:
    """Frames of a gymnasium goal env: the task's env made again with ``render_mode="rgb_array"``.

    Args:
        env (GymGoalEnv): the task's env (one copy).

    Keyword Args:
        size (int): frame width and height in pixels.
        zoom (float): the env camera's distance is divided by this.
    """

    def __init__(self, env: GymGoalEnv, *, size: int, zoom: float) -> None:
        import gymnasium

        spec = env.gym_env.spec
        modes = env.gym_env.metadata.get("render_modes", [])
        if spec is None or "rgb_array" not in modes:
            raise RenderError(
                f"{spec.id if spec else type(env.gym_env.unwrapped).__name__} cannot be rendered: it has no rgb_array mode."
            )
        self.size = size
        try:
            twin = gymnasium.make(spec, render_mode="rgb_array", width=size, height=size)
        except TypeError:  # an env with a fixed frame size: frames are resized instead
            twin = gymnasium.make(spec, render_mode="rgb_array")
        self.fps = twin.metadata.get("render_fps") or DEFAULT_FPS
        try:
            self._set_up_camera(twin, spec.id, zoom)
        except BaseException:
            twin.close()
            raise
        self._gym = twin
        self.env = GymGoalEnv(
            twin, success_key=env.success_key, success_threshold=env.success_threshold, device=env.device
        )

    @staticmethod
    def _set_up_camera(twin, env_id: str, zoom: float) -> None:
        renderer = getattr(twin.unwrapped, "mujoco_renderer", None)
        if renderer is None:
            if zoom != 1.0:
                raise RenderError(f"{env_id} has no MuJoCo camera to zoom: leave --zoom at 1.")
            return
        GymScene._use_offscreen_gl()
        if zoom != 1.0:
            camera = dict(renderer.default_cam_config or {})
            if "distance" not in camera:
                raise RenderError(f"{env_id}'s camera sets no distance to zoom: leave --zoom at 1.")
            # read when the viewer opens, at the first frame
            renderer.default_cam_config = {**camera, "distance": camera["distance"] / zoom}

    @staticmethod
    def _use_offscreen_gl() -> None:
        backend = find_gl_backend()
        if backend is None:
            tried = os.environ.get("MUJOCO_GL") or ", ".join(GL_BACKENDS)
            raise RenderError(
                f"MuJoCo cannot open an offscreen GL context here (MUJOCO_GL tried: {tried}); "
                f"install EGL or OSMesa with: {SETUP}"
            )
        # gymnasium reads MUJOCO_GL when its viewer opens, at the first frame
        os.environ["MUJOCO_GL"] = backend

    def new_episode(self) -> None:
        """Nothing to forget: each frame is the simulator's state."""

    def frame(self, state) -> np.ndarray:
        """The simulator drawn now (``state``, the step's tensordict, is not needed)."""
        image = np.asarray(self._gym.render())
        if image.shape[:2] != (self.size, self.size):
            from PIL import Image

            image = np.asarray(Image.fromarray(image).resize((self.size, self.size)))
        return image

    def close(self) -> None:
        # frees the GL context now: left to the interpreter's exit it reports errors
        self.env.close()


class PointScene:
    """Frames of the point mass drawn by matplotlib: the box, the goal's success ball, the
    point and its trail, for 2-D and 3-D boxes.

    Args:
        env (PointGoalEnv): the task's env (one copy).

    Keyword Args:
        size (int): frame width and height in pixels.
        zoom (float): must be 1 (the whole box is drawn).
    """

    def __init__(self, env: PointGoalEnv, *, size: int, zoom: float) -> None:
        if env.goal_dim not in (2, 3):
            raise RenderError(f"a {env.goal_dim}-D point mass cannot be rendered: only 2-D and 3-D boxes are drawn.")
        if zoom != 1.0:
            raise RenderError("the point mass is drawn whole: leave --zoom at 1.")
        self.env, self.size, self.fps = env, size, DEFAULT_FPS
        self._trail: list[np.ndarray] = []

    def new_episode(self) -> None:
        """Starts a new trail."""
        self._trail = []

    def frame(self, state) -> np.ndarray:
        """The box, the goal and the point at ``state`` (a reset's or a step's ``"next"``)."""
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        env = self.env
        position = state["achieved_goal"].cpu().numpy()
        goal = state["desired_goal"].cpu().numpy()
        self._trail.append(position)
        trail = np.stack(self._trail)
        success = bool(state["is_success"])
        dpi = 100
        figure = Figure(figsize=(self.size / dpi, self.size / dpi), dpi=dpi)
        canvas = FigureCanvasAgg(figure)
        three_d = env.goal_dim == 3
        ax = figure.add_axes((0.02, 0.02, 0.96, 0.96), projection="3d" if three_d else None)
        limits = (env.low, env.high)
        ax.set_xlim(*limits)
        ax.set_ylim(*limits)
        ax.set_xticks([])
        ax.set_yticks([])
        if three_d:
            ax.set_zlim(*limits)
            ax.set_zticks([])
            # the success ball as a sphere's wireframe
            u, v = np.mgrid[0 : 2 * np.pi : 16j, 0 : np.pi : 8j]
            r = env.threshold
            ax.plot_wireframe(
                goal[0] + r * np.cos(u) * np.sin(v),
                goal[1] + r * np.sin(u) * np.sin(v),
                goal[2] + r * np.cos(v),
                color="tab:green",
                linewidth=0.5,
            )
        else:
            ax.set_aspect("equal")
            from matplotlib.patches import Circle

            ax.add_patch(Circle(goal, env.threshold, color="tab:green", alpha=0.4))
        ax.plot(*trail.T, color="tab:blue", linewidth=1, alpha=0.6)
        ax.plot(*goal[:, None], marker="x", color="tab:green", markersize=6)
        ax.plot(*position[:, None], marker="o", color="tab:green" if success else "tab:blue", markersize=6)
        canvas.draw()
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        self.env.close()


def make_scene(env: EnvBase, *, size: int, zoom: float):
    """The scene that draws ``env``'s frames (:class:`GymScene` or :class:`PointScene`).

    Raises:
        RenderError: for an env with neither renderer, or without a working GL backend.
    """
    if isinstance(env, GymGoalEnv):
        return GymScene(env, size=size, zoom=zoom)
    if isinstance(env, PointGoalEnv):
        return PointScene(env, size=size, zoom=zoom)
    raise RenderError(f"{type(env).__name__} cannot be rendered: neither a gymnasium goal env nor the point mass.")


# --------------------------------------------------------------------------- the file
def check_animation_path(path: Path) -> None:
    """Raises :class:`RenderError` unless ``path`` can be written: a ``.gif``, or an ``.mp4``
    with imageio-ffmpeg installed (checked before any episode is played)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".mp4":
        try:
            import imageio  # noqa: F401
            import imageio_ffmpeg  # noqa: F401  (imageio's ffmpeg plugin runs its binary)
        except ImportError:
            raise RenderError(
                f"writing {Path(path).name} needs imageio and imageio-ffmpeg: pip install imageio imageio-ffmpeg (or {SETUP})"
            ) from None
    elif suffix != ".gif":
        raise RenderError(f"{path}: the animation is written as .gif or .mp4, not {suffix or 'a file without suffix'}.")


def write_animation(path: Path, episodes: list[list[np.ndarray]], *, fps: float, hold: float = 0.5) -> int:
    """Writes the episodes' frames one after the other as a GIF (Pillow) or an MP4 (imageio-ffmpeg).

    Args:
        path (path-like): ends in ``.gif`` or ``.mp4``.
        episodes (list of lists of arrays): each episode's ``[H, W, 3]`` uint8 frames.

    Keyword Args:
        fps (float): frames per second.
        hold (float): seconds each episode's last frame stays on screen beyond its own.
            Defaults to ``0.5``.

    Returns:
        the number of frames written (a GIF merges identical neighbours into one, a hold
        into its frame's duration; an MP4 repeats the held frame).

    Raises:
        RenderError: for another suffix, or an MP4 without imageio-ffmpeg.
    """
    path = Path(path)
    check_animation_path(path)
    frames = [frame for episode in episodes for frame in episode]
    if path.suffix.lower() == ".gif":
        from PIL import Image

        # GIF delays are hundredths of a second
        step = 10 * max(1, round(100 / fps))
        durations = [step] * len(frames)
        end = 0
        for episode in episodes:
            end += len(episode)
            durations[end - 1] += int(1000 * hold)
        first, *rest = [Image.fromarray(frame) for frame in frames]
        first.save(path, save_all=True, append_images=rest, duration=durations, loop=0)
        return len(frames)
    import imageio.v2 as imageio

    held = [frame for episode in episodes for frame in episode + [episode[-1]] * round(hold * fps)]
    # macro_block_size=1: the frames keep their size (not padded up to multiples of 16)
    imageio.mimwrite(path, held, fps=fps, macro_block_size=1)
    return len(held)


# --------------------------------------------------------------------------- playing
def render_policy(
    run_dir: Path,
    *,
    cycle: int | None = None,
    episodes: int = 3,
    steps: int | None = None,
    every: int = 1,
    size: int = 240,
    zoom: float = 1.0,
    fps: float | None = None,
    hold: float = 0.5,
    seed: int | None = None,
    out: Path | None = None,
) -> Rendering:
    """Plays a run's policy for ``episodes`` deterministic episodes on the task's own goals and
    writes their frames to an animation.

    Args:
        run_dir (path-like): a run folder of ``recipes/train.py``.

    Keyword Args:
        cycle (int, optional): play the policy kept after this cycle (``policies/``). Defaults
            to the actor of the run's last checkpoint.
        episodes (int): episodes, played one after the other. Defaults to ``3``.
        steps (int, optional): steps per episode. Defaults to the task's episode length.
        every (int): keep every ``every``-th frame (and each episode's last). Defaults to ``1``.
        size (int): frame width and height in pixels. Defaults to ``240``.
        zoom (float): MuJoCo's camera distance is divided by this. Defaults to ``1.0``.
        fps (float, optional): frames per second of the file. Defaults to the env's own speed
            (its ``render_fps``, or 25) divided by ``every``: the episodes play in real time.
        hold (float): seconds each episode's last frame stays on screen. Defaults to ``0.5``.
        seed (int, optional): seed of the first episode (the others follow from it). Defaults
            to the seed of the cycle's test, whose first episode is then the first played.
        out (path-like, optional): ``.gif`` or ``.mp4``. Defaults to
            ``run_dir / "render-cycle-NNNNN.gif"``.

    Returns:
        a :class:`Rendering`: the file, the cycle, each episode's success, the frame count.

    Raises:
        RenderError: see the module's docstring.
        ValueError: for a non-positive ``episodes``, ``steps``, ``every``, ``size``, ``zoom``
            or ``fps``, or a negative ``hold``.

    Examples:
        >>> rendering = render_policy("benchmarks/runs/push/FetchPush-her-seed0", episodes=1)  # doctest: +SKIP
        >>> rendering.path.name
        'render-cycle-00050.gif'
    """
    for name, value in (
        ("episodes", episodes),
        ("steps", steps),
        ("every", every),
        ("size", size),
        ("zoom", zoom),
        ("fps", fps),
    ):
        if value is not None and not value > 0:
            raise ValueError(f"{name} must be positive, got {value}.")
    if hold < 0:
        raise ValueError(f"hold must not be negative, got {hold}.")
    run_dir = Path(run_dir)
    if out is not None:
        check_animation_path(out)
    cfg, weights, cycle = load_policy(run_dir, cycle)
    torch.set_num_threads(1)
    task = get_task(cfg.task)
    env = task.make(cfg.goal_distribution, num_envs=1)
    try:
        scene = make_scene(env, size=size, zoom=zoom)
    except BaseException:
        env.close()
        raise
    if scene.env is not env:
        env.close()  # the scene plays on its own copy
    try:
        actor, _, _ = make_networks(cfg, scene.env)
        actor.load_state_dict(weights)
        scene.env.set_seed(episode_seed(cfg, cycle - 1, TEST_STREAM) if seed is None else seed)
        frames, successes = [], []
        for _ in range(episodes):
            played, success = play_episode(scene, actor, steps or task.episode_length)
            # every every-th frame, and the last: the episode's end is what one looks for
            frames.append(played[::every] + ([played[-1]] if (len(played) - 1) % every else []))
            successes.append(success)
    finally:
        scene.close()
    out = Path(out) if out is not None else run_dir / f"render-cycle-{cycle:05d}.gif"
    written = write_animation(out, frames, fps=fps or scene.fps / every, hold=hold)
    return Rendering(path=out, cycle=cycle, successes=successes, frames=written)


@torch.no_grad()
def play_episode(scene, actor, steps: int) -> tuple[list[np.ndarray], bool]:
    """One deterministic episode of at most ``steps`` steps: its frames (the reset's, then one
    per step) and its success at the last step."""
    scene.new_episode()
    state = scene.env.reset()
    frames = [scene.frame(state)]
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(steps):
            stepped = scene.env.step(actor(state))
            reached = stepped["next"]
            frames.append(scene.frame(reached))
            if reached["done"].any():
                break
            state = step_mdp(stepped)
    return frames, bool(reached["is_success"])


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run", type=Path, help="a run folder of recipes/train.py")
    parser.add_argument(
        "--cycle", type=int, help="play the policy kept after this cycle (default: the last checkpoint's actor)"
    )
    parser.add_argument("--episodes", type=int, default=3, help="episodes (default 3)")
    parser.add_argument("--steps", type=int, help="steps per episode (default: the task's episode length)")
    parser.add_argument(
        "--every", type=int, default=1, help="keep every k-th frame and each episode's last (default 1)"
    )
    parser.add_argument("--size", type=int, default=240, help="frame width and height in pixels (default 240)")
    parser.add_argument("--zoom", type=float, default=1.0, help="MuJoCo camera distance divided by this (default 1)")
    parser.add_argument("--fps", type=float, help="frames per second (default: real time)")
    parser.add_argument("--hold", type=float, default=0.5, help="seconds each episode's last frame stays (default 0.5)")
    parser.add_argument("--seed", type=int, help="seed of the first episode (default: the cycle's test seed)")
    parser.add_argument("--out", type=Path, help="a .gif or .mp4 file (default: RUN/render-cycle-NNNNN.gif)")
    args = parser.parse_args(argv)
    try:
        rendering = render_policy(
            args.run,
            cycle=args.cycle,
            episodes=args.episodes,
            steps=args.steps,
            every=args.every,
            size=args.size,
            zoom=args.zoom,
            fps=args.fps,
            hold=args.hold,
            seed=args.seed,
            out=args.out,
        )
    except (RenderError, ValueError) as err:
        print(f"render.py: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    wins = sum(rendering.successes)
    print(
        f"{rendering.path}: cycle {rendering.cycle}, {len(rendering.successes)} episodes ({wins} succeeded), "
        f"{rendering.frames} frames"
    )


if __name__ == "__main__":
    main()
