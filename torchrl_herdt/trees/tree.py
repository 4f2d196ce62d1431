"""Binary decision trees as fixed-capacity tensors (DESIGN 4.6)."""

from __future__ import annotations

import os

import torch
from torch import nn

from torchrl_herdt.trees.grammar import TreeArrays

__all__ = ["DecisionTree", "route_to_leaf", "leaf_boxes", "ACTION_NAMES"]

#: Readable names of the grid actions (paper Table 2).
ACTION_NAMES = ("+x", "-x", "+y", "-y", "+z", "-z")
_VAR_NAMES = ("x", "y", "z")
_FORMAT = "torchrl_herdt.DecisionTree"
_BUFFERS = ("feature", "comparison", "threshold", "left", "right", "leaf_action", "num_nodes")


def route_to_leaf(
    cells: torch.Tensor,
    feature: torch.Tensor,
    comparison: torch.Tensor,
    threshold: torch.Tensor,
    left: torch.Tensor,
    right: torch.Tensor,
    num_nodes: torch.Tensor,
) -> torch.Tensor:
    """Leaf index reached by each cell: a bounded-depth walk, batched over trees and cells.

    Args:
        cells (Tensor): long ``[N, D]`` (one cell per tree row).
        feature, comparison, threshold, left, right (Tensor): long ``[N, C]`` node arrays
            (see :class:`~torchrl_herdt.trees.grammar.TreeArrays`).
        num_nodes (Tensor): long ``[N]``; a tree with 0 internal nodes is the single leaf 0.

    Returns:
        long ``[N]`` leaf indices.

    Examples:
        >>> f, c, t = torch.tensor([[0]]), torch.tensor([[0]]), torch.tensor([[5]])
        >>> route_to_leaf(torch.tensor([[3, 0]]), f, c, t, torch.tensor([[-1]]), torch.tensor([[-2]]), torch.tensor([1]))
        tensor([0])
    """
    n, capacity = feature.shape
    rows = torch.arange(n, device=cells.device)
    code = torch.where(num_nodes > 0, 0, -1)
    # Children have larger indices than their parents, so depth < capacity.
    for _ in range(capacity):
        internal = code >= 0
        if not bool(internal.any()):
            break
        node = code.clamp_min(0)
        value = cells[rows, feature[rows, node]]
        thr = threshold[rows, node]
        cond = torch.where(comparison[rows, node] == 0, value < thr, value > thr)
        nxt = torch.where(cond, left[rows, node], right[rows, node])
        code = torch.where(internal, nxt, code)
    return -code - 1


def leaf_boxes(arrays: TreeArrays, *, input_dim: int, cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The axis-aligned box of grid cells that each leaf covers, for a batch of trees.

    A tree partitions the grid: leaf ``l`` of tree ``n`` holds exactly the cells ``c`` with
    ``lo[n, l] <= c < hi[n, l]`` in every dimension. Used to tabulate a tree's routing.

    Args:
        arrays (TreeArrays): trees ``[N, C]``.

    Keyword Args:
        input_dim (int): D.
        cells (int): cells per dimension.

    Returns:
        ``(lo, hi)`` long ``[N, C + 1, D]``; unused leaves get an empty box (``lo = hi = 0``).

    Examples:
        >>> from torchrl_herdt.trees.grammar import map_genotypes
        >>> arrays = map_genotypes(torch.tensor([[0, 0, 0, 0, 7, 0, 0]]), input_dim=2)
        >>> lo, hi = leaf_boxes(arrays, input_dim=2, cells=20)
        >>> lo[0, :2].tolist(), hi[0, :2].tolist()
        ([[0, 0], [7, 0]], [[7, 20], [20, 20]])
    """
    feature, comparison, threshold = arrays.feature, arrays.comparison, arrays.threshold
    n, capacity = feature.shape
    device = feature.device
    rows = torch.arange(n, device=device)
    node_lo = torch.zeros(n, capacity, input_dim, dtype=torch.long, device=device)
    node_hi = torch.full((n, capacity, input_dim), cells, dtype=torch.long, device=device)
    leaf_lo = torch.zeros(n, capacity + 1, input_dim, dtype=torch.long, device=device)
    leaf_hi = torch.zeros(n, capacity + 1, input_dim, dtype=torch.long, device=device)
    dims = torch.arange(input_dim, device=device)
    # A single-leaf tree (no internal node) covers the whole grid with leaf 0.
    single = arrays.num_nodes == 0
    leaf_hi[:, 0] = torch.where(single[:, None], cells, 0)
    for j in range(capacity):
        exists = j < arrays.num_nodes
        lo, hi = node_lo[:, j], node_hi[:, j]
        onehot = dims[None, :] == feature[:, j, None]
        thr = threshold[:, j, None]
        is_lt = comparison[:, j, None] == 0
        # then: x < t  or  x > t (x >= t + 1); else: x >= t  or  x <= t (x < t + 1)
        then_lo = torch.where(onehot & ~is_lt, torch.maximum(lo, thr + 1), lo)
        then_hi = torch.where(onehot & is_lt, torch.minimum(hi, thr), hi)
        else_lo = torch.where(onehot & is_lt, torch.maximum(lo, thr), lo)
        else_hi = torch.where(onehot & ~is_lt, torch.minimum(hi, thr + 1), hi)
        for child, c_lo, c_hi in ((arrays.left[:, j], then_lo, then_hi), (arrays.right[:, j], else_lo, else_hi)):
            to_node = exists & (child >= 0)
            to_leaf = exists & (child < 0)
            ni = child.clamp(0, capacity - 1)
            li = (-child - 1).clamp(0, capacity)
            node_lo[rows, ni] = torch.where(to_node[:, None], c_lo, node_lo[rows, ni])
            node_hi[rows, ni] = torch.where(to_node[:, None], c_hi, node_hi[rows, ni])
            leaf_lo[rows, li] = torch.where(to_leaf[:, None], c_lo, leaf_lo[rows, li])
            leaf_hi[rows, li] = torch.where(to_leaf[:, None], c_hi, leaf_hi[rows, li])
    return leaf_lo, leaf_hi


class DecisionTree(nn.Module):
    """Binary decision trees over integer grid cells, one per track, held as buffers.

    Each track ``k`` holds up to ``capacity`` internal nodes ``if x_f (<|>) t then ... else
    ...`` and ``capacity + 1`` leaves, each with a grid action (paper Table 2). The shapes
    never change after construction, so ``state_dict``, ``.to()`` and the collectors' in-place
    weight sync work.

    Args:
        feature (Tensor): long ``[K, C]`` input variable tested by each node.
        comparison (Tensor): long ``[K, C]``, 0 for ``<`` and 1 for ``>``.
        threshold (Tensor): long ``[K, C]`` constants.
        left (Tensor): long ``[K, C]`` child when the condition holds (``>= 0``: node,
            ``-(l + 1)``: leaf ``l``).
        right (Tensor): long ``[K, C]`` child otherwise.
        leaf_action (Tensor): long ``[K, C + 1]`` action of each leaf.
        num_nodes (Tensor): long ``[K]`` internal nodes in use (0: the tree is leaf 0).

    Keyword Args:
        input_dim (int): number of input variables D (2 or 3).
        num_actions (int, optional): defaults to ``2 * input_dim``.

    Examples:
        >>> tree = DecisionTree.from_arrays(
        ...     torch.tensor([[0]]), torch.tensor([[0]]), torch.tensor([[9]]),
        ...     torch.tensor([[-1]]), torch.tensor([[-2]]), torch.tensor([[0, 2]]),
        ...     torch.tensor([1]), input_dim=2)
        >>> tree(torch.tensor([[8, 10], [9, 10]]))
        tensor([0, 2])
        >>> print(tree.to_text())
        if x < 9:
            +x (action 0)
        else:
            +y (action 2)
    """

    def __init__(
        self,
        feature: torch.Tensor,
        comparison: torch.Tensor,
        threshold: torch.Tensor,
        left: torch.Tensor,
        right: torch.Tensor,
        leaf_action: torch.Tensor,
        num_nodes: torch.Tensor,
        *,
        input_dim: int,
        num_actions: int | None = None,
    ) -> None:
        super().__init__()
        if input_dim < 1:
            raise ValueError(f"input_dim must be positive, got {input_dim}.")
        num_actions = 2 * input_dim if num_actions is None else int(num_actions)
        tensors = dict(
            feature=feature,
            comparison=comparison,
            threshold=threshold,
            left=left,
            right=right,
            leaf_action=leaf_action,
            num_nodes=num_nodes,
        )
        tensors = {k: torch.as_tensor(v) for k, v in tensors.items()}
        for name, value in tensors.items():
            if value.is_floating_point():
                raise TypeError(f"{name} must be an integer tensor, got {value.dtype}.")
        if tensors["feature"].ndim != 2:
            raise ValueError(f"feature must have shape [K, C], got {tuple(tensors['feature'].shape)}.")
        k, c = tensors["feature"].shape
        expected = {name: (k, c) for name in ("comparison", "threshold", "left", "right")}
        expected["leaf_action"] = (k, c + 1)
        expected["num_nodes"] = (k,)
        for name, shape in expected.items():
            if tuple(tensors[name].shape) != shape:
                raise ValueError(f"{name} must have shape {list(shape)}, got {list(tensors[name].shape)}.")
        t = tensors
        if ((t["feature"] < 0) | (t["feature"] >= input_dim)).any():
            raise ValueError(f"feature values must lie in [0, {input_dim}).")
        if ((t["comparison"] < 0) | (t["comparison"] > 1)).any():
            raise ValueError("comparison values must be 0 (<) or 1 (>).")
        if ((t["leaf_action"] < 0) | (t["leaf_action"] >= num_actions)).any():
            raise ValueError(f"leaf_action values must lie in [0, {num_actions}).")
        if ((t["num_nodes"] < 0) | (t["num_nodes"] > c)).any():
            raise ValueError(f"num_nodes must lie in [0, {c}].")
        for name in ("left", "right"):
            if ((t[name] >= c) | (t[name] < -(c + 1))).any():
                raise ValueError(f"{name} children must lie in [-{c + 1}, {c}).")
        self.input_dim = int(input_dim)
        self.num_actions = num_actions
        for name in _BUFFERS:
            self.register_buffer(name, t[name].to(torch.long).clone())

    @classmethod
    def from_arrays(cls, *args, **kwargs) -> "DecisionTree":
        """Alias of the constructor (reads well next to :meth:`from_tree_arrays`)."""
        return cls(*args, **kwargs)

    @classmethod
    def from_tree_arrays(
        cls, arrays: TreeArrays, leaf_action: torch.Tensor, *, input_dim: int, num_actions: int | None = None
    ) -> "DecisionTree":
        """A tree with one track per row of mapped genotypes ``arrays [K, C]``."""
        return cls(
            arrays.feature,
            arrays.comparison,
            arrays.threshold,
            arrays.left,
            arrays.right,
            leaf_action,
            arrays.num_nodes,
            input_dim=input_dim,
            num_actions=num_actions,
        )

    @property
    def num_tracks(self) -> int:
        return self.feature.shape[0]

    @property
    def capacity(self) -> int:
        return self.feature.shape[1]

    def leaf(self, cells: torch.Tensor, track: torch.Tensor | None = None) -> torch.Tensor:
        """Leaf index ``long [*B]`` reached by ``cells [*B, D]`` in tree ``track [*B]``."""
        if not isinstance(cells, torch.Tensor) or cells.ndim == 0 or cells.shape[-1] != self.input_dim:
            shape = tuple(cells.shape) if isinstance(cells, torch.Tensor) else type(cells).__name__
            raise ValueError(f"cells must have shape [*B, {self.input_dim}], got {shape}.")
        if cells.is_floating_point():
            raise TypeError(f"cells must be integer grid cells, got {cells.dtype}; map positions with a GoalGrid.")
        batch = cells.shape[:-1]
        if track is None:
            if self.num_tracks != 1:
                raise ValueError(f"this tree has {self.num_tracks} tracks: pass track [*B].")
            track = torch.zeros(batch, dtype=torch.long, device=cells.device)
        else:
            track = torch.as_tensor(track, device=cells.device)
            if track.shape != batch:
                if track.shape == (*batch, 1):
                    track = track.squeeze(-1)
                else:
                    track = track.expand(batch) if track.ndim <= len(batch) else track
                    if track.shape != batch:
                        raise ValueError(f"track must have shape {tuple(batch)}, got {tuple(track.shape)}.")
            track = track.to(torch.long)
            if ((track < 0) | (track >= self.num_tracks)).any():
                raise ValueError(f"track values must lie in [0, {self.num_tracks}).")
        flat_cells = cells.reshape(-1, self.input_dim).to(torch.long)
        flat_track = track.reshape(-1)
        leaf = route_to_leaf(
            flat_cells,
            self.feature[flat_track],
            self.comparison[flat_track],
            self.threshold[flat_track],
            self.left[flat_track],
            self.right[flat_track],
            self.num_nodes[flat_track],
        )
        return leaf.reshape(batch)

    def forward(self, cells: torch.Tensor, track: torch.Tensor | None = None) -> torch.Tensor:
        """Action index ``long [*B]`` for ``cells long [*B, D]`` (tree ``track [*B]``)."""
        leaf = self.leaf(cells, track)
        if track is None:
            track = torch.zeros_like(leaf)
        else:
            track = torch.as_tensor(track, device=leaf.device).to(torch.long).reshape(leaf.shape)
        return self.leaf_action[track, leaf]

    # ------------------------------------------------------------------ rendering
    def _check_track(self, track: int) -> int:
        track = int(track)
        if not 0 <= track < self.num_tracks:
            raise ValueError(f"track must lie in [0, {self.num_tracks}), got {track}.")
        return track

    def _nodes(self, track: int):
        k = self._check_track(track)
        return (
            self.feature[k].tolist(),
            self.comparison[k].tolist(),
            self.threshold[k].tolist(),
            self.left[k].tolist(),
            self.right[k].tolist(),
            self.leaf_action[k].tolist(),
            int(self.num_nodes[k]),
        )

    def _var(self, f: int) -> str:
        return _VAR_NAMES[f] if self.input_dim <= 3 else f"x{f}"

    def _action(self, a: int) -> str:
        name = ACTION_NAMES[a] if self.num_actions <= 6 else f"a{a}"
        return f"{name} (action {a})"

    def to_text(self, track: int = 0) -> str:
        """Readable ``if/else`` rendering of the tree of ``track``."""
        feature, comparison, threshold, left, right, leaf_action, num_nodes = self._nodes(track)
        lines: list[str] = []

        def emit(code: int, indent: int) -> None:
            pad = "    " * indent
            if code < 0:
                lines.append(pad + self._action(leaf_action[-code - 1]))
                return
            op = "<" if comparison[code] == 0 else ">"
            lines.append(f"{pad}if {self._var(feature[code])} {op} {threshold[code]}:")
            emit(left[code], indent + 1)
            lines.append(pad + "else:")
            emit(right[code], indent + 1)

        emit(0 if num_nodes > 0 else -1, 0)
        return "\n".join(lines)

    def size(self, track: int | None = None):
        """Number of internal nodes (all tracks ``long [K]``, or an int for one track)."""
        if track is None:
            return self.num_nodes.clone()
        return int(self.num_nodes[self._check_track(track)])

    def plot(self, path, track: int = 0, *, title: str | None = None) -> None:
        """Draw the tree of ``track`` as a node-link picture and save it (PNG by extension).

        Needs matplotlib (imported here, not at package import); the backend is the caller's
        choice (matplotlib picks a non-interactive one where there is no display).
        """
        import matplotlib.pyplot as plt

        feature, comparison, threshold, left, right, leaf_action, num_nodes = self._nodes(track)
        positions: dict[int, tuple[float, float]] = {}
        labels: dict[int, str] = {}
        edges: list[tuple[int, int, str]] = []
        counter = [0]
        uid = [0]

        def layout(code: int, depth: int) -> int:
            me = uid[0]
            uid[0] += 1
            if code < 0:
                positions[me] = (counter[0], -depth)
                counter[0] += 1
                labels[me] = (
                    f"leaf {-code - 1}\n{ACTION_NAMES[leaf_action[-code - 1]] if self.num_actions <= 6 else leaf_action[-code - 1]}"
                )
                return me
            a = layout(left[code], depth + 1)
            b = layout(right[code], depth + 1)
            positions[me] = ((positions[a][0] + positions[b][0]) / 2, -depth)
            op = "<" if comparison[code] == 0 else ">"
            labels[me] = f"node {code}\n{self._var(feature[code])} {op} {threshold[code]}"
            edges.extend([(me, a, "True"), (me, b, "False")])
            return me

        layout(0 if num_nodes > 0 else -1, 0)
        width = max(4.0, 1.4 * counter[0])
        height = max(3.0, 1.3 * (1 - min(p[1] for p in positions.values())))
        fig, ax = plt.subplots(figsize=(width, height))
        for parent, child, text in edges:
            (x0, y0), (x1, y1) = positions[parent], positions[child]
            ax.plot([x0, x1], [y0, y1], color="0.4", zorder=1)
            ax.text((x0 + x1) / 2, (y0 + y1) / 2, text, fontsize=7, color="0.3", ha="center")
        for key, (x, y) in positions.items():
            is_leaf = labels[key].startswith("leaf")
            ax.text(
                x,
                y,
                labels[key],
                ha="center",
                va="center",
                fontsize=8,
                zorder=2,
                bbox=dict(boxstyle="round", fc="#d9f2d9" if is_leaf else "#dde7f7", ec="0.3"),
            )
        ax.set_axis_off()
        ax.set_xlim(-1, counter[0])
        ax.set_ylim(min(p[1] for p in positions.values()) - 0.7, 0.7)
        if title:
            ax.set_title(title, fontsize=8)
        fig.tight_layout()
        fig.savefig(path, dpi=120)
        plt.close(fig)

    # ------------------------------------------------------------------ persistence
    def save(self, path) -> None:
        """Write the tree to ``path`` (a ``torch.save`` file of tensors and ints only)."""
        payload = {"format": _FORMAT, "version": 1, "input_dim": self.input_dim, "num_actions": self.num_actions}
        payload.update({name: getattr(self, name).detach().cpu() for name in _BUFFERS})
        tmp = f"{os.fspath(path)}.tmp"
        torch.save(payload, tmp)
        os.replace(tmp, path)

    @classmethod
    def load(cls, path, *, map_location="cpu") -> "DecisionTree":
        """Read a tree written by :meth:`save` (``torch.load(weights_only=True)``).

        Raises:
            ValueError: naming the file when it is unreadable, not a DecisionTree file, or
                holds inconsistent arrays.
        """
        try:
            payload = torch.load(path, map_location=map_location, weights_only=True)
        except FileNotFoundError:
            raise
        except Exception as err:  # corrupt or foreign pickle
            raise ValueError(f"{os.fspath(path)!r} is not a readable DecisionTree file: {err}") from err
        if not isinstance(payload, dict) or payload.get("format") != _FORMAT:
            raise ValueError(f"{os.fspath(path)!r} is not a DecisionTree file (missing format tag {_FORMAT!r}).")
        missing = [k for k in (*_BUFFERS, "input_dim", "num_actions") if k not in payload]
        if missing:
            raise ValueError(f"{os.fspath(path)!r} is missing entries {missing}.")
        try:
            return cls(
                *(payload[name] for name in _BUFFERS),
                input_dim=int(payload["input_dim"]),
                num_actions=int(payload["num_actions"]),
            )
        except (ValueError, TypeError) as err:
            raise ValueError(f"{os.fspath(path)!r} holds an inconsistent DecisionTree: {err}") from err

    def extra_repr(self) -> str:
        return (
            f"num_tracks={self.num_tracks}, capacity={self.capacity}, input_dim={self.input_dim}, "
            f"num_actions={self.num_actions}, nodes={self.num_nodes.tolist() if self.num_tracks <= 8 else '...'}"
        )
