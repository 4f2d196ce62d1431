import pytest
import torch

# Two-core CI machines: one intra-op thread keeps the suite predictable and avoids
# oversubscription when pytest and a collector share the CPU.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield


@pytest.fixture(autouse=True)
def _training_runs_are_marked_slow(request, monkeypatch):
    """``pytest -m "not slow"`` is the quick loop: a test that trains in this process must say
    so with ``@pytest.mark.slow``, or it fails here, naming the marker it lacks."""
    if request.node.get_closest_marker("slow") is not None:
        return
    try:
        from recipes import run_folder
    except ImportError:  # the library's own tests run without the recipes' extras
        return

    def refuse(cfg):
        raise AssertionError(
            f"{request.node.nodeid} trains a run ({cfg.task}, {cfg.cycles} cycles): mark it @pytest.mark.slow"
        )

    monkeypatch.setattr(run_folder, "open_run", refuse)
