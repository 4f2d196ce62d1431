"""Test rollouts of a deterministic policy: in this process, or in a process of its own.

A cycle's test (the paper's success rate, DESIGN 4.10: deterministic episodes on the task's
own goals) needs nothing from the training after it but the policy's weights at the
cycle's end. :class:`ProcessEvaluator` plays it on another core from a copy of those
weights while training goes on, so that on two cores the test episodes leave the learner's
critical path; :func:`success_rate` is the same test played here, and both give the same
number for the same weights and seed.
"""

from __future__ import annotations

import copy
import queue
import signal
import traceback
import weakref
from typing import Callable

import torch
from tensordict.nn import TensorDictModuleBase
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

__all__ = ["ProcessEvaluator", "success_rate"]


@torch.no_grad()
def success_rate(env: EnvBase, policy, num_rollouts: int, episode_length: int, *, seed: int | None = None) -> float:
    """Success rate of ``policy`` played deterministically on ``env``'s own goals (success at
    the episode's last step, the ``("next", "is_success")`` entry).

    ``env`` may be batched: each rollout then plays one episode per copy, and the rate is
    taken over the first ``num_rollouts`` episodes. With ``seed`` the env is seeded first, so
    the same seed plays the same test episodes.

    Examples:
        >>> import torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_herdt import PointGoalEnv
        >>> env = PointGoalEnv(2, batch_size=(4,))
        >>> still = TensorDictModule(lambda obs: torch.zeros(*obs.shape[:-1], 2), ["observation"], ["action"])
        >>> rate = success_rate(env, still, 8, episode_length=50)
        >>> 0.0 <= rate <= 1.0
        True
    """
    if seed is not None:
        env.set_seed(seed)
    successes = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        while sum(s.numel() for s in successes) < num_rollouts:
            rollout = env.rollout(episode_length, policy, break_when_any_done=False)
            successes.append(rollout["next", "is_success"][..., -1].float().reshape(-1))
    return torch.cat(successes)[:num_rollouts].mean().item()


def _serve(env_fn, policy, num_rollouts: int, episode_length: int, num_threads: int, requests, replies) -> None:
    """The evaluator process: one test per request, until ``None``."""
    # Ctrl-C reaches the whole process group: the parent decides what it means (a checkpoint
    # keeps the weights of every test not reported yet)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    torch.set_num_threads(num_threads)
    env = None
    try:
        env = env_fn()
        while (request := requests.get()) is not None:
            label, seed, weights = request
            policy.load_state_dict(weights)
            replies.put((label, success_rate(env, policy, num_rollouts, episode_length, seed=seed), None))
    except BaseException:  # reported to the parent, which raises it
        replies.put((None, None, traceback.format_exc()))
    finally:
        if env is not None:
            env.close()


def _stop_process(process, requests, replies) -> None:
    if process.is_alive():
        requests.put(None)
        process.join(timeout=10)
    if process.is_alive():
        process.terminate()
        process.join()
    requests.close()
    replies.close()


class ProcessEvaluator:
    """Plays the test episodes of a policy in a process of its own while training goes on.

    :meth:`submit` hands the process a snapshot of the policy's weights (its ``state_dict``,
    so an observation normaliser inside the policy comes with them) under a label and the
    seed of the test env; the process loads them into its own copy of the policy and plays
    :func:`success_rate`'s test. :meth:`results` returns the tests that have finished. The
    live policy may change as soon as :meth:`submit` returns, and the rate is the one
    :func:`success_rate` gives for the snapshot on an env built by ``env_fn`` and seeded
    with ``seed``: the process changes when the number is known, not what it is.

    Tests not reported yet are :attr:`pending` (label -> seed and weights); a checkpoint
    that keeps them can :meth:`submit` them again after a restart.

    Args:
        env_fn (callable): builds the test env; called once, in the process (a picklable
            function or ``functools.partial``).
        policy (TensorDictModuleBase): the deterministic policy; a copy of it goes to the
            process when it starts (its structure; the weights come with each submit), so the
            process never shares the live policy's memory.

    Keyword Args:
        num_rollouts (int): test episodes per submit.
        episode_length (int): steps per episode.
        num_threads (int, optional): torch threads of the process. Defaults to ``1``.
        start_method (str, optional): how the process starts (``torch.multiprocessing``);
            ``"spawn"`` does not inherit this process's thread pools, but re-imports what
            ``env_fn`` and the policy are made of: things defined in a script read from stdin
            (``python -``) cannot be found there (use a file, or ``"fork"``). Defaults to ``"spawn"``.

    Examples:
        >>> import functools, torch
        >>> from tensordict.nn import TensorDictModule
        >>> from torchrl_herdt import PointGoalEnv
        >>> policy = TensorDictModule(torch.nn.Linear(4, 2), ["observation"], ["action"])
        >>> evaluator = ProcessEvaluator(
        ...     functools.partial(PointGoalEnv, 2, batch_size=(4,)), policy, num_rollouts=8, episode_length=50
        ... )
        >>> evaluator.submit(1, seed=0)
        >>> rates = evaluator.results(wait=True)  # {1: rate}
        >>> list(rates)
        [1]
        >>> evaluator.close()
    """

    def __init__(
        self,
        env_fn: Callable[[], EnvBase],
        policy: TensorDictModuleBase,
        *,
        num_rollouts: int,
        episode_length: int,
        num_threads: int = 1,
        start_method: str = "spawn",
    ) -> None:
        if num_rollouts < 1 or episode_length < 1:
            raise ValueError(f"num_rollouts and episode_length must be >= 1, got {num_rollouts} and {episode_length}.")
        self.policy = policy
        self.num_rollouts = num_rollouts
        self.episode_length = episode_length
        self.pending: dict[int, dict] = {}
        ctx = torch.multiprocessing.get_context(start_method)
        # the process gets a copy of its own: handing it ``policy`` itself would move the live
        # parameters into memory shared with it (torch's multiprocessing pickler shares tensors),
        # so each test would play the weights training keeps changing, and its load_state_dict
        # would write the snapshot back into the learner's parameters
        process_policy = copy.deepcopy(policy)
        self._requests = ctx.Queue()
        self._replies = ctx.Queue()
        self._process = ctx.Process(
            target=_serve,
            args=(env_fn, process_policy, num_rollouts, episode_length, num_threads, self._requests, self._replies),
            daemon=True,  # never outlives the learner
            name="ProcessEvaluator",
        )
        self._process.start()
        # an evaluator dropped without close() (an exception in the training loop) stops its process too
        self._stop = weakref.finalize(self, _stop_process, self._process, self._requests, self._replies)

    def submit(self, label: int, *, seed: int, weights: dict | None = None) -> None:
        """Queues one test of the policy's current weights (or of ``weights``, a state dict
        saved from :attr:`pending`) on the env seeded with ``seed``."""
        if label in self.pending:
            raise ValueError(f"a test labelled {label} is already pending.")
        if weights is None:
            weights = {k: v.detach().clone() for k, v in self.policy.state_dict().items()}
        self.pending[label] = {"seed": seed, "weights": weights}
        self._requests.put((label, seed, weights))

    def results(self, *, wait: bool = False) -> dict[int, float]:
        """The success rates of the tests finished since the last call, by label; with
        ``wait=True`` every pending test's. Raises ``RuntimeError`` if the process failed."""
        finished = {}
        while self.pending:
            try:
                label, rate, error = self._replies.get(timeout=1.0) if wait else self._replies.get_nowait()
            except queue.Empty:
                if not self._process.is_alive():
                    raise RuntimeError(
                        f"the evaluator process exited (code {self._process.exitcode}) with the tests "
                        f"{sorted(self.pending)} unplayed."
                    ) from None
                if not wait:
                    break
                continue
            if error is not None:
                raise RuntimeError(f"the evaluator process failed:\n{error}")
            self.pending.pop(label)
            finished[label] = rate
        return finished

    def close(self) -> None:
        """Stops the process (tests still pending are dropped; :attr:`pending` keeps them)."""
        self._stop()

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_rollouts={self.num_rollouts}, episode_length={self.episode_length}, "
            f"pending={sorted(self.pending)}, alive={self._process.is_alive()})"
        )
