import pytest
import torch

# Two-core CI machines: one intra-op thread keeps the suite predictable and avoids
# oversubscription when pytest and a collector share the CPU.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
