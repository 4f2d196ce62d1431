import torch

from torchrl_herdt.trees.grammar import map_genotypes, max_internal_nodes
from torchrl_herdt.trees.tree import DecisionTree


def _text(genotype, dim=2, **kw):
    arrays = map_genotypes(torch.tensor([genotype]), input_dim=dim, **kw)
    return arrays


def test_single_node_tree():
    # dt, if, var=41%2=1 (y), op=3%2=1 (>), const=27%20=7, leaf, leaf
    a = _text([5, 9, 41, 3, 27, 4, 6])
    assert a.valid.item() and a.num_nodes.item() == 1 and a.num_leaves.item() == 2
    assert (a.feature[0, 0].item(), a.comparison[0, 0].item(), a.threshold[0, 0].item()) == (1, 1, 7)
    assert (a.left[0, 0].item(), a.right[0, 0].item()) == (-1, -2)
    assert a.codons_used.item() == 7


def test_leftmost_expansion_nested_then_branch():
    # root: x < 9 ; then -> if (codon 1): y > 11 ; its then leaf, else leaf ; root else leaf
    g = [0, 0, 0, 0, 9, 1, 0, 1, 1, 11, 0, 0, 0]
    a = _text(g)
    assert a.valid.item() and a.num_nodes.item() == 2 and a.codons_used.item() == 13
    assert a.feature[0, :2].tolist() == [0, 1]
    assert a.comparison[0, :2].tolist() == [0, 1]
    assert a.threshold[0, :2].tolist() == [9, 11]
    # root then -> node 1, root else -> leaf 2 (leaves numbered left to right)
    assert a.left[0, 0].item() == 1 and a.right[0, 0].item() == -3
    assert a.left[0, 1].item() == -1 and a.right[0, 1].item() == -2
    tree = DecisionTree.from_tree_arrays(a, torch.tensor([[0, 2, 3] + [0] * (a.feature.shape[1] - 2)]), input_dim=2)
    assert tree.to_text() == (
        "if x < 9:\n    if y > 11:\n        +x (action 0)\n    else:\n        +y (action 2)\nelse:\n    -y (action 3)"
    )


def test_else_branch_expanded_after_then_subtree():
    # root y > 3: then leaf (0), else if (1): x < 15 (codons if=7, var 2->0, op 4->0, c 35->15), leaves
    g = [3, 3, 1, 1, 3, 0, 1, 7, 2, 4, 35, 0, 0]
    a = _text(g)
    assert a.valid.item() and a.num_nodes.item() == 2
    assert a.left[0, 0].item() == -1 and a.right[0, 0].item() == 1
    assert a.threshold[0, 1].item() == 15 and a.feature[0, 1].item() == 0
    assert (a.left[0, 1].item(), a.right[0, 1].item()) == (-2, -3)


def test_3d_variable_choice_and_constants_shared():
    a = _text([0, 0, 5, 0, 39, 0, 0], dim=3)  # var 5 % 3 = 2 (z), const 39 % 20 = 19
    assert a.feature[0, 0].item() == 2 and a.threshold[0, 0].item() == 19


def test_invalid_out_of_codons_no_wrapping():
    # The root needs 5 codons and two action codons; 6 codons are not enough.
    assert not _text([0, 0, 0, 0, 9, 0]).valid.item()
    # Growth that runs off the end (action=if at the last codons).
    assert not _text([0, 0, 0, 0, 9, 1, 0, 0]).valid.item()
    # Trailing unused codons are fine.
    assert _text([0, 0, 0, 0, 9, 0, 0, 1, 1, 1]).valid.item()


def test_invalid_over_capacity():
    g = [0, 0, 0, 0, 9, 1, 0, 1, 1, 11, 0, 0, 0]
    assert _text(g, capacity=2).valid.item()
    assert not _text(g, capacity=1).valid.item()


def test_batched_equals_one_by_one_and_never_crashes():
    g = torch.randint(0, 40001, (64, 100))
    batched = map_genotypes(g, input_dim=3)
    for i in range(64):
        single = map_genotypes(g[i : i + 1], input_dim=3)
        for name in batched._fields:
            assert torch.equal(getattr(batched, name)[i], getattr(single, name)[0]), name
    assert batched.num_nodes.max() <= max_internal_nodes(100) == 16
    codons = torch.where(batched.valid, 6 * batched.num_nodes + 1, 0)
    assert torch.equal(codons[batched.valid], batched.codons_used[batched.valid])
    assert batched.valid.any() and (~batched.valid).any()
