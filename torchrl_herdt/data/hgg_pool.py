"""The achieved-goal trajectory pool of Hindsight Goal Generation (HGG, Ren et al., 2019)."""

from __future__ import annotations

from typing import Callable

import torch
from torch import nn

from torchrl_herdt.goals import goal_distance

__all__ = ["AchievedGoalPool"]


def _distance_name(distance: Callable | None) -> str:
    """How a repr names a goal distance: ``euclidean`` for ``None``, else the callable's name."""
    if distance is None:
        return "euclidean"
    return getattr(distance, "__qualname__", None) or repr(distance)


def _adopt_loaded_shapes(module: nn.Module, state_dict: dict, prefix: str, names) -> None:
    """Reshapes the lazily sized buffers ``names`` to the shapes saved in ``state_dict``.

    Buffers whose size is only known after the first data (trajectory length, observation
    size) start empty; ``load_state_dict`` copies in place and would refuse the saved shape.
    """
    for name in names:
        saved = state_dict.get(prefix + name)
        current = getattr(module, name)
        if saved is not None and saved.shape != current.shape:
            setattr(module, name, torch.empty(saved.shape, dtype=saved.dtype, device=current.device))


class AchievedGoalPool(nn.Module):
    """A FIFO of the achieved-goal trajectories HGG matches its goals against.

    Holds at most ``pool_size`` trajectories, each the achieved goals of one episode,
    ``[T + 1, G]`` (the reset's then one per step), with the episode's first observation
    (the state ``s_0`` HGG's critic values the goals from). As in the HGG paper and its
    authors' code, only episodes whose achieved goal moved (``||ag_T - ag_0|| > min_move``,
    or ``distance(ag_0, ag_T) > min_move``) enter, and the newest replace the oldest once the
    pool is full.

    Storage is one ring of tensors, written in one indexed copy per :meth:`extend`: no Python
    loop over trajectories. The buffers are sized at the first :meth:`extend` (trajectory
    length, goal and observation sizes come from the data) and live in the ``state_dict``;
    loading one into a fresh pool restores it exactly.

    Args:
        pool_size (int, optional): the most trajectories held. Defaults to ``1000`` (the
            authors').

    Keyword Args:
        min_move (float, optional): a trajectory enters only if its achieved goal ended
            farther than this from where it started (goal-space units, metres for Fetch).
            Defaults to ``0.01`` (the authors').
        distance (callable, optional): ``distance(goal_a [B, G], goal_b [B, G]) -> [B]``, how
            far a trajectory's first and last achieved goals are apart for the ``min_move``
            test, e.g. :func:`~torchrl_herdt.goals.detour_distance` (the authors' in
            the obstacle setting). Not part of the ``state_dict``. Defaults to ``None``: the
            Euclidean distance.

    Examples:
        >>> import torch
        >>> pool = AchievedGoalPool(2)
        >>> line = torch.linspace(0, 1, 5).unsqueeze(-1).expand(5, 2)  # moves 1.41
        >>> still = torch.zeros(5, 2)                                  # does not move
        >>> pool.extend(torch.stack([line, still, 2 * line]), torch.zeros(3, 4))
        2
        >>> len(pool), pool.achieved_goals[:, -1]
        (2, tensor([[1., 1.],
                [2., 2.]]))
        >>> _ = pool.extend(3 * line[None], torch.zeros(1, 4))  # full: the oldest goes
        >>> pool.achieved_goals[:, -1]
        tensor([[2., 2.],
                [3., 3.]])
    """

    _LAZY_BUFFERS = ("_achieved", "_observation")

    def __init__(
        self,
        pool_size: int = 1000,
        *,
        min_move: float = 0.01,
        distance: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    ) -> None:
        super().__init__()
        if isinstance(pool_size, bool) or not isinstance(pool_size, int) or pool_size < 1:
            raise ValueError(f"pool_size must be a positive int, got {pool_size!r}.")
        min_move = float(min_move)
        if not min_move >= 0:
            raise ValueError(f"min_move must be >= 0, got {min_move}.")
        if distance is not None and not callable(distance):
            raise TypeError(f"distance must be callable, got {type(distance).__name__}.")
        self.pool_size = pool_size
        self.min_move = min_move
        # a plain reference (nn.Module.__setattr__ would register a module distance as a
        # submodule, and the state_dict would change)
        self.__dict__["_distance"] = distance
        self.register_buffer("_achieved", torch.zeros(0, 0, 0))
        self.register_buffer("_observation", torch.zeros(0, 0))
        # trajectories ever written; the next one goes to row ``inserted % pool_size``
        self.register_buffer("inserted", torch.zeros((), dtype=torch.long))

    @property
    def distance(self) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None:
        """The distance of the ``min_move`` test (``None``: Euclidean)."""
        return self.__dict__["_distance"]

    def __len__(self) -> int:
        return min(int(self.inserted), self.pool_size)

    @property
    def achieved_goals(self) -> torch.Tensor:
        """The held trajectories' achieved goals ``[len, T + 1, G]``, oldest first."""
        return self._achieved[self._chronological()]

    @property
    def initial_observations(self) -> torch.Tensor:
        """The held trajectories' first observations ``[len, O]``, oldest first."""
        return self._observation[self._chronological()]

    def _chronological(self) -> torch.Tensor:
        n, device = len(self), self._achieved.device
        # once the ring has wrapped, its oldest row is the one written to next
        start = int(self.inserted) % self.pool_size if int(self.inserted) > self.pool_size else 0
        return (torch.arange(n, device=device) + start) % max(n, 1)

    def extend(self, achieved_goals: torch.Tensor, initial_observations: torch.Tensor) -> int:
        """Adds the trajectories that moved; returns how many entered.

        Args:
            achieved_goals (torch.Tensor): ``[B, T + 1, G]``, each episode's achieved goals
                from its reset to its last step.
            initial_observations (torch.Tensor): ``[B, O]``, each episode's observation at
                reset.
        """
        if achieved_goals.ndim != 3:
            raise ValueError(f"achieved_goals must be [B, T + 1, G], got shape {tuple(achieved_goals.shape)}.")
        if initial_observations.ndim != 2 or initial_observations.shape[0] != achieved_goals.shape[0]:
            raise ValueError(
                f"initial_observations must be [B, O] with B={achieved_goals.shape[0]}, got shape "
                f"{tuple(initial_observations.shape)}."
            )
        if self._achieved.numel() == 0 and int(self.inserted) == 0:
            self._achieved = torch.zeros(
                self.pool_size,
                *achieved_goals.shape[1:],
                dtype=achieved_goals.dtype,
                device=self._achieved.device,
            )
            self._observation = torch.zeros(
                self.pool_size,
                initial_observations.shape[1],
                dtype=initial_observations.dtype,
                device=self._observation.device,
            )
        if achieved_goals.shape[1:] != self._achieved.shape[1:]:
            raise ValueError(
                f"the pool holds trajectories of shape {tuple(self._achieved.shape[1:])}, got "
                f"{tuple(achieved_goals.shape[1:])}: every episode must have the same length."
            )
        if initial_observations.shape[1] != self._observation.shape[1]:
            raise ValueError(
                f"the pool holds observations of size {self._observation.shape[1]}, got "
                f"{initial_observations.shape[1]}."
            )
        achieved_goals = achieved_goals.to(self._achieved)
        initial_observations = initial_observations.to(self._observation)
        moved_by = (self.distance or goal_distance)(achieved_goals[:, 0], achieved_goals[:, -1])
        if moved_by.shape != achieved_goals.shape[:1]:
            raise ValueError(
                f"distance must give one distance per trajectory, [{achieved_goals.shape[0]}], got shape "
                f"{tuple(moved_by.shape)}."
            )
        moved = moved_by > self.min_move
        achieved_goals, initial_observations = achieved_goals[moved], initial_observations[moved]
        n = achieved_goals.shape[0]
        if n == 0:
            return 0
        # more than a pool in one call: only the newest pool_size would survive the FIFO
        keep = min(n, self.pool_size)
        rows = (int(self.inserted) + (n - keep) + torch.arange(keep, device=self._achieved.device)) % self.pool_size
        self._achieved[rows] = achieved_goals[n - keep :]
        self._observation[rows] = initial_observations[n - keep :]
        self.inserted += n
        return n

    def _load_from_state_dict(self, state_dict, prefix, *args, **kwargs):
        _adopt_loaded_shapes(self, state_dict, prefix, self._LAZY_BUFFERS)
        super()._load_from_state_dict(state_dict, prefix, *args, **kwargs)

    def extra_repr(self) -> str:
        return (
            f"pool_size={self.pool_size}, min_move={self.min_move}, distance={_distance_name(self.distance)}, "
            f"len={len(self)}"
        )
