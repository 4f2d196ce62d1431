"""ProportionalSampler: draws in proportion to priorities, survives dumps/loads, rejects bad priorities."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_herdt.data import ProportionalSampler


def _buffer(capacity=8):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity), sampler=ProportionalSampler(capacity), priority_key="priority"
    )


def test_frequencies_follow_priorities():
    rb = _buffer()
    priority = torch.tensor([1.0, 0.0, 2.0, 5.0, 0.0, 0.0, 2.0, 0.0])
    rb.extend(TensorDict({"x": torch.arange(8), "priority": priority}, [8]))
    torch.manual_seed(0)
    counts = torch.bincount(rb.sample(40000)["x"], minlength=8).float()
    torch.testing.assert_close(counts / counts.sum(), priority / priority.sum(), atol=0.01, rtol=0)
    assert "priority_weight" not in rb.sample(4).keys()  # no importance weights


def test_only_written_rows_are_drawn_and_overwritten_rows_take_new_priorities():
    rb = _buffer(capacity=6)
    rb.extend(TensorDict({"x": torch.arange(3), "priority": torch.tensor([0.0, 0.0, 1.0])}, [3]))
    assert rb.sample(500)["x"].unique().tolist() == [2]
    rb.extend(TensorDict({"x": torch.arange(3, 9), "priority": torch.tensor([1.0, 0, 0, 0, 0, 0])}, [6]))  # wraps
    assert rb.sample(500)["x"].unique().tolist() == [3]


def test_rows_without_priority_take_the_largest_seen_and_zeros_fall_back_to_uniform():
    sampler = ProportionalSampler(4, eps=0.0)
    storage = LazyTensorStorage(4)
    storage.set(torch.arange(4), TensorDict({"x": torch.arange(4)}, [4]))
    sampler.extend(torch.arange(4))
    assert sampler.priority.tolist() == [1.0] * 4
    sampler.update_priority(torch.arange(4), torch.zeros(4))
    index, info = sampler.sample(storage, 1000)
    assert info == {} and index.unique().numel() == 4


def test_dumps_loads_and_state_dict_round_trip(tmp_path):
    rb = _buffer()
    rb.extend(TensorDict({"x": torch.arange(5), "priority": torch.tensor([0.0, 3.0, 1.0, 0.0, 2.0])}, [5]))
    rb.dumps(tmp_path / "rb")
    other = _buffer()
    other.loads(tmp_path / "rb")
    assert torch.equal(other.sampler.priority, rb.sampler.priority)
    torch.manual_seed(3)
    a = rb.sample(64)["x"]
    torch.manual_seed(3)
    assert torch.equal(other.sample(64)["x"], a)
    fresh = ProportionalSampler(8)
    fresh.load_state_dict(rb.sampler.state_dict())
    assert torch.equal(fresh.priority, rb.sampler.priority)
    with pytest.raises(ValueError, match="saved priorities for"):
        ProportionalSampler(9).load_state_dict(rb.sampler.state_dict())
    with pytest.raises(FileNotFoundError, match="no saved priorities"):
        ProportionalSampler(8).loads(tmp_path / "nowhere")


@pytest.mark.parametrize(
    "priority, match",
    [
        (torch.tensor([-1.0, 1.0]), ">= 0"),
        (torch.tensor([float("nan"), 1.0]), "finite"),
        (torch.ones(3), "3 priorities for 2 rows"),
    ],
)
def test_bad_priorities_are_rejected(priority, match):
    with pytest.raises(ValueError, match=match):
        ProportionalSampler(4).update_priority(torch.tensor([0, 1]), priority)


def test_bad_construction_and_index():
    with pytest.raises(ValueError, match="max_capacity"):
        ProportionalSampler(0)
    with pytest.raises(ValueError, match="eps"):
        ProportionalSampler(4, eps=-1.0)
    with pytest.raises(IndexError, match="out of"):
        ProportionalSampler(4).update_priority(torch.tensor([4]), 1.0)
    with pytest.raises(RuntimeError, match="empty"):
        ProportionalSampler(4).sample(LazyTensorStorage(4), 2)
    assert repr(ProportionalSampler(4)) == "ProportionalSampler(max_capacity=4, eps=1e-08)"
