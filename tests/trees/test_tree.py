import pytest
import torch
from hypothesis import given, settings, strategies as st

from torchrl_herdt.trees.fitness import _cell_ids, _LeafLookup
from torchrl_herdt.trees.grammar import map_genotypes
from torchrl_herdt.trees.tree import DecisionTree, leaf_boxes


def _random_tree(num_tracks, dim, seed):
    gen = torch.Generator().manual_seed(seed)
    # many candidates: random genotypes are often invalid (out of codons)
    g = torch.randint(0, 40001, (64 * num_tracks, 100), generator=gen)
    arrays = map_genotypes(g, input_dim=dim)
    keep = arrays.valid.nonzero().squeeze(-1)[:num_tracks]
    assert keep.numel() == num_tracks, "too few valid random genotypes"

    arrays = type(arrays)(*(t[keep] for t in arrays))
    leaf_action = torch.randint(0, 2 * dim, (keep.numel(), arrays.feature.shape[1] + 1), generator=gen)
    return DecisionTree.from_tree_arrays(arrays, leaf_action, input_dim=dim)


def _reference_action(tree, cell, k):
    """Plain per-sample walk over Python lists."""
    f, c, t, left, right = (
        getattr(tree, n)[k].tolist() for n in ("feature", "comparison", "threshold", "left", "right")
    )
    code = 0 if tree.num_nodes[k] > 0 else -1
    while code >= 0:
        x = cell[f[code]]
        cond = x < t[code] if c[code] == 0 else x > t[code]
        code = left[code] if cond else right[code]
    return tree.leaf_action[k, -code - 1].item()


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]), tracks=st.integers(1, 4))
def test_batched_forward_matches_reference(seed, dim, tracks):
    tree = _random_tree(tracks, dim, seed)
    gen = torch.Generator().manual_seed(seed + 1)
    cells = torch.randint(-1, 21, (3, 5, dim), generator=gen)
    track = torch.randint(0, tree.num_tracks, (3, 5), generator=gen)
    out = tree(cells, track)
    assert out.shape == (3, 5) and out.dtype == torch.long
    for i in range(3):
        for j in range(5):
            assert out[i, j].item() == _reference_action(tree, cells[i, j].tolist(), track[i, j].item())


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), dim=st.sampled_from([2, 3]))
def test_leaf_boxes_and_lookup_table_match_walk(seed, dim):
    tree = _random_tree(6, dim, seed)
    arrays = map_genotypes(
        torch.randint(0, 40001, (6, 100), generator=torch.Generator().manual_seed(seed)), input_dim=dim
    )
    lookup = _LeafLookup(arrays, dim=dim, cells=20, num_leaves=17)
    cells = torch.randint(0, 20, (6, dim), generator=torch.Generator().manual_seed(seed + 7))
    t = DecisionTree.from_tree_arrays(
        arrays._replace(num_nodes=torch.where(arrays.valid, arrays.num_nodes, 0)),
        torch.zeros(6, 17, dtype=torch.long),
        input_dim=dim,
    )
    walk = t.leaf(cells, torch.arange(6))
    table = lookup(_cell_ids(cells, 20)) - torch.arange(6) * 17
    assert torch.equal(walk[arrays.valid], table[arrays.valid])
    lo, hi = leaf_boxes(arrays, input_dim=dim, cells=20)
    inside = ((cells[:, None] >= lo) & (cells[:, None] < hi)).all(-1)
    assert torch.equal(inside[arrays.valid].sum(-1), torch.ones(int(arrays.valid.sum()), dtype=torch.long))
    del tree


def test_single_track_requires_no_track_and_errors():
    tree = _random_tree(3, 2, 0)
    with pytest.raises(ValueError, match="track"):
        tree(torch.zeros(4, 2, dtype=torch.long))
    with pytest.raises(ValueError, match=r"\[\*B, 2\]"):
        tree(torch.zeros(4, 3, dtype=torch.long), torch.zeros(4, dtype=torch.long))
    with pytest.raises(TypeError, match="integer"):
        tree(torch.zeros(4, 2), torch.zeros(4, dtype=torch.long))
    with pytest.raises(ValueError, match="leaf_action"):
        DecisionTree(
            tree.feature,
            tree.comparison,
            tree.threshold,
            tree.left,
            tree.right,
            tree.leaf_action + 10,
            tree.num_nodes,
            input_dim=2,
        )


def test_buffers_state_dict_and_in_place_sync():
    a, b = _random_tree(2, 3, 1), _random_tree(2, 3, 2)
    assert set(a.state_dict()) == {"feature", "comparison", "threshold", "left", "right", "leaf_action", "num_nodes"}
    ptr = a.feature.data_ptr()
    a.load_state_dict(b.state_dict())
    assert a.feature.data_ptr() == ptr
    cells = torch.randint(0, 20, (10, 3))
    track = torch.randint(0, 2, (10,))
    assert torch.equal(a(cells, track), b(cells, track))
    assert "num_tracks=2" in repr(a)


def test_save_load_round_trip_and_corrupt_file(tmp_path):
    tree = _random_tree(3, 2, 3)
    path = tmp_path / "tree.pt"
    tree.save(path)
    loaded = DecisionTree.load(path)
    for name, value in tree.state_dict().items():
        assert torch.equal(value, loaded.state_dict()[name])
    assert loaded.to_text(2) == tree.to_text(2)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="bad.pt"):
        DecisionTree.load(bad)
    other = tmp_path / "other.pt"
    torch.save(
        {
            "format": "torchrl_herdt.DecisionTree",
            "version": 1,
            "input_dim": 2,
            "num_actions": 4,
            **{k: v for k, v in tree.state_dict().items() if k != "leaf_action"},
            "leaf_action": torch.zeros(3, 2, dtype=torch.long),
        },
        other,
    )
    with pytest.raises(ValueError, match="other.pt"):
        DecisionTree.load(other)


def test_text_and_plot(tmp_path):
    tree = _random_tree(1, 2, 4)
    text = tree.to_text()
    assert text.startswith("if ") and text.count("if ") == tree.size(0)
    path = tmp_path / "tree.png"
    tree.plot(path)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
