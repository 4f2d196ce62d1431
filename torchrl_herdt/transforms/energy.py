"""Trajectory energy (Zhao & Tresp, 2018) for energy-based prioritised hindsight replay.

Sparse-reward manipulation learns from the few episodes in which the object moved; uniform
replay spends most updates on episodes where nothing happened. Energy-based prioritisation
samples an episode with probability proportional to how much work was done on the object:
the potential and kinetic energy the achieved goal gains, step by step, clipped per step.
The HGG codebase (which the HERDT authors forked) turns it on by default for both HER and
its curriculum.

:class:`EpisodeEnergyTransform` computes that energy on ``rb.extend`` and writes it, per
row, under a priority key; :func:`~torchrl_herdt.data.make_her_replay_buffer`
with ``energy=`` pairs it with TorchRL's
:class:`~torchrl.data.replay_buffers.PrioritizedSampler` (``alpha=1``, ``beta=0``: sampling
proportional to the energy, no importance weights), so each transition is drawn with its
episode's energy.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torchrl.envs.transforms import Transform

from torchrl_herdt.episodes import episode_layout, next_key, row_done, row_traj

__all__ = ["EpisodeEnergyTransform"]


class EpisodeEnergyTransform(Transform):
    """Writes each row's episode energy on ``extend`` (energy-based prioritised replay).

    For an episode with achieved goals ``ag_0 .. ag_T`` (``achieved_goal`` and
    ``("next", achieved_goal)`` of its rows), the energy at step ``t >= 1`` is

    ``E_t = w_potential * gravity * mass * (ag_t[h] - ag_0[h]) + w_kinetic * mass * |ag_t - ag_{t-1}|^2 / (2 dt^2)``

    (``h`` the height coordinate; no potential term when ``height_dim`` is ``None``), and the
    episode's energy is ``sum_t clip(E_t - E_{t-1}, 0, clip_energy)`` with ``E_0 = 0``: the
    energy the achieved goal gained, step by step, each step's gain capped. Every row of the
    episode gets that value under ``out_key``. With the defaults this is the trajectory energy
    of the HGG codebase for the Fetch tasks (``dt = 0.04`` s, one env step).

    It is an inverse transform: ``rb.extend`` runs it on the rows about to be written, after
    :class:`~torchrl_herdt.transforms.HERRelabelTransform` has grouped them into whole
    episodes (put it *before* the HER transform in a :class:`~torchrl.envs.transforms.Compose`,
    since ``extend`` runs the chain backwards, or let
    :func:`~torchrl_herdt.data.make_her_replay_buffer` do it with ``energy=``).
    Episodes are told apart by ``traj_key`` when present and by ``done_key`` flags otherwise;
    on sample it passes data through.

    Keyword Args:
        achieved_goal_key (NestedKey, optional): the achieved goal (the object's position on
            Fetch). Defaults to ``"achieved_goal"``.
        out_key (NestedKey, optional): where the episode energy goes. Defaults to
            ``"episode_energy"``.
        done_key (NestedKey, optional): end-of-episode flag under ``"next"``. Defaults to ``"done"``.
        traj_key (NestedKey, optional): trajectory id separating interleaved envs' episodes;
            ``None`` ignores it. Defaults to ``("collector", "traj_ids")``.
        clip_energy (float, optional): cap on one step's energy gain (``> 0``). Defaults to
            ``0.5``.
        dt (float, optional): seconds per env step (``> 0``). Defaults to ``0.04``.
        height_dim (int, optional): goal coordinate holding the height, for the potential
            term; ``None`` drops the term (goals without a height). Defaults to ``2``.
        gravity (float, optional): defaults to ``9.81``.
        mass (float, optional): defaults to ``1.0``.
        w_potential (float, optional): weight of the potential term. Defaults to ``1.0``.
        w_kinetic (float, optional): weight of the kinetic term. Defaults to ``1.0``.

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> ag = torch.zeros(6, 3)
        >>> ag_next = ag.clone()
        >>> ag_next[3:, 0] = torch.tensor([0.004, 0.008, 0.012])   # the second episode pushes the object
        >>> ag[4:, 0] = ag_next[3:5, 0]
        >>> batch = TensorDict({
        ...     "achieved_goal": ag, ("next", "achieved_goal"): ag_next,
        ...     ("next", "done"): torch.tensor([0, 0, 1, 0, 0, 1], dtype=torch.bool).unsqueeze(-1),
        ... }, batch_size=[6])
        >>> EpisodeEnergyTransform().inv(batch)["episode_energy"]
        tensor([0.0000, 0.0000, 0.0000, 0.0050, 0.0050, 0.0050])
    """

    def __init__(
        self,
        *,
        achieved_goal_key: NestedKey = "achieved_goal",
        out_key: NestedKey = "episode_energy",
        done_key: NestedKey = "done",
        traj_key: NestedKey | None = ("collector", "traj_ids"),
        clip_energy: float = 0.5,
        dt: float = 0.04,
        height_dim: int | None = 2,
        gravity: float = 9.81,
        mass: float = 1.0,
        w_potential: float = 1.0,
        w_kinetic: float = 1.0,
    ) -> None:
        for name, value in (("clip_energy", clip_energy), ("dt", dt), ("mass", mass)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"{name} must be a number > 0, got {value!r}.")
        for name, value in (("gravity", gravity), ("w_potential", w_potential), ("w_kinetic", w_kinetic)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
                raise ValueError(f"{name} must be a number >= 0, got {value!r}.")
        if height_dim is not None and (
            isinstance(height_dim, bool) or not isinstance(height_dim, int) or height_dim < 0
        ):
            raise ValueError(f"height_dim must be a goal coordinate (an int >= 0) or None, got {height_dim!r}.")
        self.achieved_goal_key = unravel_key(achieved_goal_key)
        self.next_achieved_goal_key = next_key(achieved_goal_key)
        self.done_key = next_key(done_key)
        self.traj_key = None if traj_key is None else unravel_key(traj_key)
        self.out_key = unravel_key(out_key)
        super().__init__(
            in_keys=[],
            out_keys=[],
            in_keys_inv=[self.achieved_goal_key, self.next_achieved_goal_key, self.done_key],
            out_keys_inv=[self.out_key],
        )
        self.clip_energy = float(clip_energy)
        self.dt = float(dt)
        self.height_dim = height_dim
        self.gravity = float(gravity)
        self.mass = float(mass)
        self.w_potential = float(w_potential)
        self.w_kinetic = float(w_kinetic)

    def episode_energy(
        self,
        achieved_goal: torch.Tensor,
        next_achieved_goal: torch.Tensor,
        done: torch.Tensor,
        traj: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """The energy of each row's episode, ``[n]``, for a flat batch of ``n`` transitions.

        Args:
            achieved_goal (Tensor): ``[n, D]``, the goal achieved before each step.
            next_achieved_goal (Tensor): ``[n, D]``, after each step.
            done (Tensor): ``[n]`` bool, the last step of an episode.
            traj (Tensor, optional): ``[n]`` trajectory ids (episodes of interleaved envs).
        """
        if achieved_goal.ndim != 2 or next_achieved_goal.shape != achieved_goal.shape:
            raise ValueError(
                f"{type(self).__name__}: achieved goals must be [n, D] before and after each step, got "
                f"{tuple(achieved_goal.shape)} and {tuple(next_achieved_goal.shape)}."
            )
        if self.height_dim is not None and self.height_dim >= achieved_goal.shape[-1]:
            raise ValueError(
                f"{type(self).__name__}: height_dim={self.height_dim} but the goals have "
                f"{achieved_goal.shape[-1]} coordinates; pass height_dim=None for goals without a height."
            )
        layout = episode_layout(done, traj)
        perm, step, episode = layout["perm"], layout["step"], layout["episode"]
        ag, ag_next = achieved_goal[perm].double(), next_achieved_goal[perm].double()
        speed2 = (ag_next - ag).pow(2).sum(-1) / self.dt**2
        energy = self.w_kinetic * 0.5 * self.mass * speed2  # E_{t+1} of row t
        if self.height_dim is not None:
            first = torch.arange(ag.shape[0], device=ag.device) - step
            lift = ag_next[:, self.height_dim] - ag[first, self.height_dim]
            energy = energy + self.w_potential * self.gravity * self.mass * lift
        before = torch.zeros_like(energy)  # E_t of row t: 0 at an episode's first step
        before[1:] = torch.where(step[1:] > 0, energy[:-1], 0.0)
        gain = (energy - before).clamp(0.0, self.clip_energy)
        total = torch.zeros(int(episode.max()) + 1 if episode.numel() else 0, dtype=gain.dtype, device=gain.device)
        total.index_add_(0, episode, gain)
        out = torch.empty_like(gain)
        out[perm] = total[episode]
        return out.to(achieved_goal.dtype if achieved_goal.is_floating_point() else torch.float32)

    def _inv_call(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if tensordict is None:  # every row was held back by the HER transform
            return None
        if tensordict.ndim == 0:
            raise ValueError(f"{type(self).__name__} needs whole episodes: use rb.extend(batch), not rb.add().")
        flat = tensordict.reshape(-1) if tensordict.ndim != 1 else tensordict
        missing = [
            k for k in (self.achieved_goal_key, self.next_achieved_goal_key, self.done_key) if flat.get(k, None) is None
        ]
        if missing:
            raise KeyError(f"{type(self).__name__}: the data lacks {missing} (keys: {list(flat.keys(True))}).")
        n = flat.shape[0]
        traj = None if self.traj_key is None else row_traj(flat.get(self.traj_key, None), n)
        energy = self.episode_energy(
            flat.get(self.achieved_goal_key),
            flat.get(self.next_achieved_goal_key),
            row_done(flat.get(self.done_key), n),
            traj,
        )
        tensordict.set(self.out_key, energy.reshape(tensordict.shape))
        return tensordict

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Passes a sample through (the energy only matters when rows are written)."""
        return tensordict

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        raise RuntimeError(
            f"{type(self).__name__} scores stored episodes: use it as a replay-buffer transform, "
            "not inside a TransformedEnv."
        )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(achieved_goal_key={self.achieved_goal_key!r}, out_key={self.out_key!r}, "
            f"clip_energy={self.clip_energy}, dt={self.dt}, height_dim={self.height_dim}, "
            f"gravity={self.gravity}, mass={self.mass}, w_potential={self.w_potential}, "
            f"w_kinetic={self.w_kinetic})"
        )
