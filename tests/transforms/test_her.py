"""Tests of HERRelabelTransform and make_her_replay_buffer (transform checklist + HER invariants)."""

from __future__ import annotations

import warnings

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, SerialEnv

from torchrl_herdt.envs.point import PointGoalEnv
from torchrl_herdt.goals import SparseGoalReward
from torchrl_herdt.data import make_her_replay_buffer
from torchrl_herdt.transforms.her import HERRelabelTransform

FAR = 1000.0  # original desired goals sit far from every achieved goal


def episodes(lengths, *, goal_dim=3, first_episode=0, interleave=False, traj=True):
    """Episodes with ``ag_t = (episode, t, 0...)`` so a goal tells where it came from.

    ``next achieved_goal`` at step t is ``(episode, t + 1, ...)``; the original desired goal
    ``(FAR + episode, ...)`` is never achieved. ``interleave`` lays out rows time-major (several
    envs written interleaved); otherwise episode after episode.
    """
    rows = []
    for e, length in enumerate(lengths, start=first_episode):
        for t in range(length):
            rows.append((e, t, t == length - 1))
    if interleave:
        rows.sort(key=lambda r: (r[1], r[0]))
    e = torch.tensor([r[0] for r in rows], dtype=torch.float32)
    t = torch.tensor([r[1] for r in rows], dtype=torch.float32)
    done = torch.tensor([r[2] for r in rows]).unsqueeze(-1)
    n = len(rows)
    pad = torch.zeros(n, goal_dim - 2)
    ag = torch.cat([e[:, None], t[:, None], pad], -1)
    nag = torch.cat([e[:, None], t[:, None] + 1, pad], -1)
    dg = torch.full((n, goal_dim), FAR) + e[:, None]
    reward_fn = SparseGoalReward(0.05)
    data = {
        "observation": torch.randn(n, 2 * goal_dim),
        "action": torch.randn(n, goal_dim),
        "achieved_goal": ag,
        "desired_goal": dg,
        "is_success": torch.zeros(n),
        "done": torch.zeros(n, 1, dtype=torch.bool),
        ("next", "observation"): torch.randn(n, 2 * goal_dim),
        ("next", "achieved_goal"): nag,
        ("next", "desired_goal"): dg.clone(),
        ("next", "reward"): reward_fn(nag, dg).unsqueeze(-1),
        ("next", "is_success"): reward_fn.success(nag, dg).float(),
        ("next", "done"): done,
        ("next", "terminated"): torch.zeros(n, 1, dtype=torch.bool),
        ("next", "truncated"): done.clone(),
    }
    if traj:
        data[("collector", "traj_ids")] = e.long()
    return TensorDict(data, batch_size=[n])


def check_relabel(td, strategy="future", lengths=None):
    """HER invariants on relabelled rows; returns the mask of relabelled rows."""
    ag, dg, nag = td["achieved_goal"], td["desired_goal"], td["next", "achieved_goal"]
    relabelled = dg[:, 0] < FAR / 2
    src_episode, src_next_step = dg[:, 0], dg[:, 1]
    own_episode, own_step = ag[:, 0], ag[:, 1]
    assert (src_episode[relabelled] == own_episode[relabelled]).all(), "episodes mixed"
    assert (dg[relabelled, 2:] == 0).all()
    if strategy == "future":
        assert (src_next_step[relabelled] >= own_step[relabelled] + 1).all()
    if strategy in ("final", "episode"):
        assert (src_next_step[relabelled] >= 1).all()
    if strategy == "final" and lengths is not None:
        expected = torch.tensor(lengths, dtype=torch.float32)[own_episode.long()]
        assert (src_next_step[relabelled] == expected[relabelled]).all()
    reward_fn = SparseGoalReward(0.05)
    torch.testing.assert_close(td["next", "reward"], reward_fn(nag, dg).unsqueeze(-1))
    torch.testing.assert_close(td["next", "is_success"], reward_fn.success(nag, dg).float())
    torch.testing.assert_close(td["next", "desired_goal"], dg)
    return relabelled


# ---------------------------------------------------------------- transform checklist
@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_no_env_call_on_collector_batch(strategy):
    lengths = [5, 3, 7, 1]
    td = episodes(lengths)
    before = td.clone()
    out = HERRelabelTransform(strategy=strategy, her_ratio=1.0)(td)
    relabelled = check_relabel(out, strategy, lengths)
    assert relabelled.all()
    torch.testing.assert_close(out["observation"], before["observation"])
    if strategy == "final":
        last = torch.tensor(lengths, dtype=torch.float32)[out["achieved_goal"][:, 0].long()]
        torch.testing.assert_close(out["desired_goal"][:, 1], last)


def test_batched_shapes_time_last():
    """A [N, T] collector batch (env dims first, time last) keeps its shape."""
    flat = episodes([4] * 6)
    batched = flat.reshape(3, 8)  # each env holds two consecutive episodes
    out = HERRelabelTransform(her_ratio=1.0)(batched)
    assert out.batch_size == torch.Size([3, 8])
    assert out["desired_goal"].shape == (3, 8, 3) and out["next", "reward"].shape == (3, 8, 1)
    check_relabel(out.reshape(-1))


def test_goal_dims_and_custom_keys():
    td = episodes([3, 4], goal_dim=5)
    td.rename_key_("achieved_goal", "ag")
    td.rename_key_(("next", "achieved_goal"), ("next", "ag"))
    td.rename_key_(("next", "reward"), ("next", "r"))
    her = HERRelabelTransform(her_ratio=1.0, achieved_goal_key="ag", reward_key="r", success_key=None)
    out = her(td)
    assert out["desired_goal"].shape == (7, 5)
    assert (out["desired_goal"][:, 0] == out["ag"][:, 0]).all()
    torch.testing.assert_close(
        out["next", "r"], SparseGoalReward(0.05)(out["next", "ag"], out["desired_goal"]).unsqueeze(-1)
    )
    # success_key=None: the success entry is left alone
    assert (out["next", "is_success"] == 0).all()


def test_in_compose_and_in_replay_buffer():
    lengths = [6, 4, 5, 5]
    compose = Compose(HERRelabelTransform(her_ratio=1.0, strategy="final"))
    check_relabel(compose(episodes(lengths)), "final", lengths)
    rb = make_her_replay_buffer(
        Compose(HERRelabelTransform(her_ratio=1.0, strategy="final")), capacity=100, batch_size=32
    )
    rb.extend(episodes(lengths))
    sample = rb.sample()
    assert sample.batch_size == torch.Size([32])
    assert check_relabel(sample, "final", lengths).all()


def test_repr_and_state():
    her = HERRelabelTransform(strategy="episode", her_ratio=0.5)
    text = repr(her)
    assert "strategy='episode'" in text and "her_ratio=0.5" in text and "SparseGoalReward" in text
    assert "episode_count" in her.state_dict()
    with pytest.raises(RuntimeError, match="replay-buffer"):
        her._call(episodes([2]))


# ---------------------------------------------------------------- HER invariants in a buffer
@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_buffer_sampling_invariants(strategy):
    lengths = [1, 2, 7, 10, 4, 3, 8]
    rb = make_her_replay_buffer(HERRelabelTransform(strategy=strategy, her_ratio=1.0), capacity=200, batch_size=20_000)
    rb.extend(episodes(lengths, interleave=True))
    assert len(rb) == sum(lengths)
    sample = rb.sample()
    assert check_relabel(sample, strategy, lengths).all()
    if strategy == "future":  # every future step t' in [t, T-1] is reachable, uniformly
        ep9 = sample["achieved_goal"][:, 0] == 3  # length 10
        first = ep9 & (sample["achieved_goal"][:, 1] == 0)
        counts = torch.bincount(sample["desired_goal"][first, 1].long(), minlength=11)[1:]
        assert (counts > 0).all()
        expected = first.sum() / 10
        assert ((counts - expected).abs() < 5 * expected.sqrt() + 1).all()


@pytest.mark.parametrize("strategy", ["future", "final", "episode"])
def test_a_relabel_draws_the_mask_and_the_goal_offsets_and_nothing_else(strategy):
    # a committed run replays only while every draw stays where it was (tests/recipes/test_replay.py):
    # n uniforms for the mask, then n integers for the goal offsets; the goal lookups draw nothing
    def next_draws(relabel):
        torch.manual_seed(3)
        relabel()
        return torch.rand(4)

    def mask_and_offsets(n):
        torch.rand(n)
        torch.randint(2**62, (n,))

    batch = episodes([3, 5, 4], interleave=True)
    in_batch = HERRelabelTransform(strategy=strategy, her_ratio=0.5)
    assert torch.equal(next_draws(lambda: in_batch(batch.clone())), next_draws(lambda: mask_and_offsets(12)))
    from_storage = HERRelabelTransform(strategy=strategy, her_ratio=0.5)
    rb = make_her_replay_buffer(from_storage, capacity=10, batch_size=16)
    rb.extend(batch)  # 12 rows in 10 slots: "episode" meets overwritten heads and takes its fallback lookup
    rows = rb.storage[torch.arange(16) % 10]  # stored rows carry their slot and bookkeeping, as a sample does
    assert rows.get(from_storage.bookkeeping_key, None) is not None and rows.get("index", None) is not None
    assert torch.equal(next_draws(lambda: from_storage(rows)), next_draws(lambda: mask_and_offsets(16)))


def test_her_ratio_respected_and_untouched_rows():
    her = HERRelabelTransform(her_ratio=0.3, recompute_reward=False)
    rb = make_her_replay_buffer(her, capacity=500, batch_size=20_000)
    data = episodes([10] * 40)
    # markers that no reward function would produce: untouched rows must keep them
    data["next", "reward"] = torch.full((400, 1), -7.0)
    data["next", "is_success"] = torch.full((400,), 0.5)
    rb.extend(data)
    sample = rb.sample()
    relabelled = sample["desired_goal"][:, 0] < FAR / 2
    assert check_relabel(sample[relabelled]).all()
    assert (sample["next", "reward"][~relabelled] == -7).all()
    # a relabelled goal may coincide with nothing else; original goals are never achieved
    rate = relabelled.float().mean().item()
    assert abs(rate - 0.3) < 4 * (0.3 * 0.7 / 20_000) ** 0.5
    keep = ~relabelled
    stored = rb.storage[sample["index"][keep]]
    for key in [
        "desired_goal",
        ("next", "desired_goal"),
        ("next", "reward"),
        ("next", "is_success"),
        "observation",
        ("next", "observation"),
    ]:
        torch.testing.assert_close(sample[key][keep], stored[key])
    # the storage itself is never modified by sampling
    torch.testing.assert_close(rb.storage[:]["desired_goal"].sort(0).values, data["desired_goal"].sort(0).values)
    assert (HERRelabelTransform(her_ratio=0.0)(episodes([3, 3]))["desired_goal"] >= FAR).all()


def test_interleaved_envs_never_mix():
    """Rows of several envs written time-major (interleaved), identified by traj ids."""
    lengths = [5, 5, 5, 5]
    out = HERRelabelTransform(her_ratio=1.0)(episodes(lengths, interleave=True))
    assert check_relabel(out).all()
    # without traj ids the layout must be episode after episode; done flags then suffice
    out = HERRelabelTransform(her_ratio=1.0)(episodes(lengths, traj=False))
    assert check_relabel(out).all()


def test_wraparound_of_full_circular_buffer():
    """Capacity not a multiple of the episode length; the buffer wraps many times."""
    torch.manual_seed(1)
    for strategy in ("future", "final", "episode"):
        rb = make_her_replay_buffer(HERRelabelTransform(strategy=strategy, her_ratio=1.0), capacity=37, batch_size=128)
        all_lengths = []
        for _ in range(12):
            lengths = torch.randint(1, 9, (4,)).tolist()
            rb.extend(episodes(lengths, first_episode=len(all_lengths), interleave=True))
            all_lengths += lengths
            assert check_relabel(rb.sample(), strategy, all_lengths).all()
        assert len(rb) == 37


def test_partial_episodes_across_extends():
    """Episodes split over batches are held back until done, then stored whole."""
    her = HERRelabelTransform(her_ratio=1.0)
    rb = make_her_replay_buffer(her, capacity=100, batch_size=64)
    data = episodes([6, 6, 6], interleave=True)  # 18 rows, time-major
    rb.extend(data[:7])  # t = 0, 1 of all three, t = 2 of the first
    assert len(rb) == 0 and her.pending.shape[0] == 7
    rb.extend(data[7:])
    assert len(rb) == 18 and her.pending is None
    assert check_relabel(rb.sample()).all()
    assert (rb.storage[:]["her_episode"][:, 0] == rb.storage[:]["achieved_goal"][:, 1]).all()
    # a single stream without traj ids: continuation by done flags
    her = HERRelabelTransform(her_ratio=1.0)
    rb = make_her_replay_buffer(her, capacity=100, batch_size=64)
    data = episodes([4, 5, 3], traj=False)
    rb.extend(data[:6])
    assert len(rb) == 4
    rb.extend(data[6:])
    assert len(rb) == 12
    assert check_relabel(rb.sample()).all()


def _collected_check(sample, collected):
    """Relabelled goals equal a next achieved goal of the same trajectory at t' >= t."""
    goal = sample["desired_goal"]
    traj = sample["collector", "traj_ids"]
    step = sample["her_episode"][:, 0]
    ref_goal = collected["next", "achieved_goal"]
    ref_traj = collected["collector", "traj_ids"]
    ref_step = collected["step"]
    same_goal = (goal[:, None] == ref_goal[None]).all(-1)
    ok = same_goal & (traj[:, None] == ref_traj[None]) & (ref_step[None] >= step[:, None])
    relabelled = (goal != sample.get("orig_goal")).any(-1)
    assert ok[relabelled].any(-1).all(), "goal not from the same trajectory at t' >= t"
    # the only rows with a goal equal to their own trajectory's are the relabelled ones
    torch.testing.assert_close(
        sample["next", "reward"],
        SparseGoalReward(0.05)(sample["next", "achieved_goal"], goal).unsqueeze(-1),
    )


@pytest.mark.parametrize("serial", [False, True])
def test_real_collector_batches(serial):
    """Collector over a batched env (partial episodes per batch) and over a SerialEnv."""
    T = 5
    if serial:
        env = SerialEnv(2, lambda: PointGoalEnv(episode_length=T, max_step=0.3))
        fpb = 2 * T * 2  # whole episodes per batch
    else:
        env = PointGoalEnv(batch_size=(3,), episode_length=T, max_step=0.3, seed=0)
        fpb = 21  # 7 steps per env: episodes continue in the next batch
    env.set_seed(0)
    her = HERRelabelTransform(her_ratio=1.0)
    rb = make_her_replay_buffer(her, capacity=1000, batch_size=128)
    collector = Collector(env, None, frames_per_batch=fpb, total_frames=fpb * 4)
    seen = []
    try:
        for batch in collector:
            flat = batch.reshape(-1)
            seen.append(flat.select("next", "collector").clone())
            rb.extend(batch)
    finally:
        collector.shutdown()
    collected = torch.cat(seen)
    # step of each collected row within its trajectory (rows of a trajectory are in time order)
    traj = collected["collector", "traj_ids"]
    order = torch.argsort(traj, stable=True)
    step = torch.empty_like(traj)
    sorted_traj = traj[order]
    start = torch.ones_like(sorted_traj, dtype=torch.bool)
    start[1:] = sorted_traj[1:] != sorted_traj[:-1]
    first_pos = torch.arange(len(traj))[start][start.cumsum(0) - 1]
    step[order] = torch.arange(len(traj)) - first_pos
    collected["step"] = step
    done_rows = int(collected["next", "done"].sum()) * T
    assert len(rb) == done_rows
    sample = rb.sample()
    stored = rb.storage[sample["index"]]
    sample["orig_goal"] = stored["desired_goal"]
    _collected_check(sample, collected)
    assert (sample["her_episode"][:, 0] + sample["her_episode"][:, 1] == T - 1).all()


# ---------------------------------------------------------------- resume
def test_state_dict_round_trip_with_pending(tmp_path):
    def build():
        return make_her_replay_buffer(HERRelabelTransform(her_ratio=0.8), capacity=40, batch_size=16)

    rb = build()
    data = episodes([5] * 12)
    rb.extend(data[:33])
    rb.extend(data[33:47])  # wraps, leaves a partial step pending
    assert rb._transform[0].pending is not None
    state = rb.state_dict()
    rb2 = build()
    rb2.load_state_dict(state)
    rb3 = build()
    rb.dumps(tmp_path / "rb")
    rb3.loads(tmp_path / "rb")
    for other in (rb2, rb3):
        her, her_o = rb._transform[0], other._transform[0]
        assert len(other) == len(rb) and other._writer._cursor == rb._writer._cursor
        assert int(her_o.episode_count) == int(her.episode_count)
        assert (her_o.pending == her.pending).all()
        assert (other.storage[:] == rb.storage[:]).all()
    rest = data[47:]
    for buffer in (rb, rb2, rb3):
        buffer.extend(rest.clone())
    torch.manual_seed(3)
    ref = rb.sample()
    for other in (rb2, rb3):
        torch.manual_seed(3)
        assert (other.sample() == ref).all()
    check_relabel(ref)


# ---------------------------------------------------------------- bad input
def test_bad_arguments():
    with pytest.raises(ValueError, match="her_ratio"):
        HERRelabelTransform(her_ratio=1.5)
    with pytest.raises(ValueError, match="her_ratio"):
        HERRelabelTransform(her_ratio=-0.1)
    with pytest.raises(TypeError, match="her_ratio"):
        HERRelabelTransform(her_ratio="0.5")
    with pytest.raises(ValueError, match="'random'"):
        HERRelabelTransform(strategy="random")
    with pytest.raises(TypeError, match="reward_fn"):
        HERRelabelTransform(reward_fn=3)
    with pytest.raises(TypeError, match="HERRelabelTransform"):
        make_her_replay_buffer(Compose(), capacity=10)
    with pytest.raises(ValueError, match="capacity"):
        make_her_replay_buffer(HERRelabelTransform(), capacity=0)


def test_bad_data():
    her = HERRelabelTransform()
    td = episodes([3, 3])
    with pytest.raises(KeyError, match="achieved_goal"):
        her(td.exclude(("next", "achieved_goal")))
    with pytest.raises(KeyError, match="done"):
        her(td.exclude(("next", "done")))
    bad = td.clone()
    bad["desired_goal"] = torch.zeros(6, 2)
    with pytest.raises(ValueError, match="Goal shape mismatch.*desired_goal"):
        her(bad)
    with pytest.raises(ValueError, match="batch_size=\\(\\)"):
        her(td[0])
    with pytest.raises(ValueError, match="reward_fn returned shape"):
        HERRelabelTransform(reward_fn=lambda ag, g: torch.zeros(2), success_key=None)(td.clone())
    with pytest.raises(TypeError, match="success"):
        HERRelabelTransform(reward_fn=lambda ag, g: -(ag - g).norm(dim=-1))(td.clone())
    rb = make_her_replay_buffer(HERRelabelTransform(), capacity=10)
    with pytest.raises(ValueError, match="extend"):
        rb.add(td[0])
    with pytest.raises(KeyError, match="desired_goal"):
        rb.extend(td.exclude("desired_goal"))
    with pytest.raises(ValueError, match="exceed the storage capacity"):
        rb.extend(episodes([11]))
    # a buffer whose transform was never bound to its storage fails at its first write
    her = HERRelabelTransform()
    unbound = TensorDictReplayBuffer(storage=LazyTensorStorage(20), transform=her)
    with pytest.raises(RuntimeError, match="register_storage"):
        unbound.extend(td)
    assert len(unbound) == 0


def test_plain_torchrl_buffer_composition_after_binding():
    # the way TorchRL users compose buffers, plus one call that binds the storage
    her = HERRelabelTransform(her_ratio=1.0)
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), transform=her, batch_size=50)
    her.register_storage(rb)
    rb.extend(episodes([10] * 3))
    sample = rb.sample()
    assert sample.shape == (50,) and check_relabel(sample).all()


def test_extend_keeps_one_reward_convention():
    data = episodes([10] * 4)
    own_reward = data["next", "reward"].clone()
    # an env paying +1 / 0 (gymnasium-robotics' mazes) instead of SparseGoalReward's -1 / 0
    data["next", "reward"] = own_reward + 1.0
    rb = make_her_replay_buffer(HERRelabelTransform(her_ratio=0.0), capacity=100, batch_size=40)
    with pytest.warns(UserWarning, match="100% of the stored rewards differ"):
        rb.extend(data)
    assert torch.equal(rb[:40]["next", "reward"], own_reward)
    assert "recompute_reward=True" in repr(rb.transform[0])
    # data already in reward_fn's convention passes silently and unchanged
    rb = make_her_replay_buffer(HERRelabelTransform(her_ratio=0.0), capacity=100, batch_size=40)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rb.extend(episodes([10] * 4))
    assert torch.equal(rb[:40]["next", "reward"], own_reward)


def test_step_output_keys_are_named_under_next_as_torchrl_losses_do():
    from torchrl_herdt.transforms import HERRelabelTransform

    t = HERRelabelTransform(reward_fn=SparseGoalReward(0.05), reward_key="reward", done_key="done")
    assert t.done_key == ("next", "done") and t.reward_key == ("next", "reward")
    with pytest.raises(ValueError, match="under 'next'"):
        HERRelabelTransform(reward_fn=SparseGoalReward(0.05), done_key=("next", "done"))
