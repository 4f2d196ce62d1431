"""Checkpoints: atomic writes, pickle-free reads, clear errors on damaged files."""

import os

import pytest
import torch

from torchrl_herdt.checkpoint import CheckpointError, load_checkpoint, save_checkpoint


def test_round_trip_of_tensors_state_dicts_and_plain_values(tmp_path):
    net = torch.nn.Linear(3, 2)
    state = {"cycle": 7, "history": [{"success_rate": 0.5}], "net": net.state_dict(), "rng": torch.get_rng_state()}
    save_checkpoint(tmp_path / "sub" / "ckpt.pt", state)  # the folder is created
    loaded = load_checkpoint(tmp_path / "sub" / "ckpt.pt")
    assert loaded["cycle"] == 7 and loaded["history"] == [{"success_rate": 0.5}]
    assert all(torch.equal(loaded["net"][k], v) for k, v in net.state_dict().items())


def test_a_failed_write_keeps_the_previous_checkpoint(tmp_path):
    path = tmp_path / "ckpt.pt"
    save_checkpoint(path, {"cycle": 1})

    class Unsaveable:
        def __reduce__(self):
            raise RuntimeError("interrupted while saving")

    with pytest.raises(RuntimeError, match="interrupted"):
        save_checkpoint(path, {"cycle": 2, "bad": Unsaveable()})
    assert load_checkpoint(path)["cycle"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["ckpt.pt"]  # no temporary file left behind


def test_damaged_or_foreign_files_raise_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="no checkpoint"):
        load_checkpoint(tmp_path / "missing.pt")
    (tmp_path / "empty.pt").write_bytes(b"")
    with pytest.raises(CheckpointError, match="empty"):
        load_checkpoint(tmp_path / "empty.pt")
    save_checkpoint(tmp_path / "ok.pt", {"w": torch.zeros(1000)})
    data = (tmp_path / "ok.pt").read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(tmp_path / "truncated.pt")
    torch.save([1, 2], tmp_path / "list.pt")
    with pytest.raises(CheckpointError, match="expected a dict"):
        load_checkpoint(tmp_path / "list.pt")


def test_loading_never_unpickles_arbitrary_objects(tmp_path):
    path = tmp_path / "evil.pt"
    torch.save({"payload": os.getcwd, "x": 1}, path)  # a pickled callable
    with pytest.raises(CheckpointError, match="corrupt"):
        load_checkpoint(path)
