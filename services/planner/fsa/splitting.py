"""Node splitting (paper 4.2.2, docs/algorithms.md section 8.2): grounded primitives from motion categories.

Pure logic, no I/O. For each node with more than one parent, every split of its parents into
two non-empty disjoint sets ``P_in`` / ``P_out`` is examined, with

    E_in  = {e in E_k : prev(e) in P_in}     D_in  = {next(e) : e in E_in}
    E_out = {e in E_k : prev(e) in P_out}    D_out = {next(e) : e in E_out}

and the node is split when (a) the frames of ``E_in`` and ``E_out`` are disjoint sets
(``'none'`` is a frame value of its own), (b) ``D_in`` and ``D_out`` are disjoint, or (c) a
two-sample Kolmogorov-Smirnov test on the segment lengths of ``E_in`` and ``E_out`` rejects
at ``alpha``. ``prev`` and ``next`` are the nodes the neighbouring segments belong to *now*
(before any split they are the neighbours' labels; the paper's edge update sets edges
between nodes, so ``D_in`` / ``D_out`` are sets of nodes).

Two slips of the paper's text are corrected here:

- It writes "split if z < K_alpha". A KS test rejects "same distribution" when the
  statistic *exceeds* the critical value, so a length difference splits when
  ``z = G sqrt(n m / (n + m)) > K_alpha`` (``G = sup |F_in - F_out|``; ``K_alpha`` the
  Kolmogorov distribution's critical value, 1.358 at alpha 0.05, Massey 1951).
- Its edge update gives both new nodes the parents ``P_in`` *and* ``P_out`` and the children
  ``D_in`` *and* ``D_out``, which would undo the split. Here node ``<k>-A`` takes ``E_in``
  (so exactly the parents ``P_in`` and the children ``D_in``) and ``<k>-B`` takes ``E_out``
  (``P_out``, ``D_out``): edges are derived from the exemplars' sequences, never set apart
  from them (:class:`~services.planner.fsa.construction.FsaGraph`).

Order, so that the result is a function of the input alone: parents in first-observed edge
order; partitions by the size of ``P_in`` (1 first), then lexicographically, ``P_in``
holding the first parent when both halves are the same size (the criteria are symmetric, so
each partition is examined once); the first partition for which a criterion holds splits
the node (all criteria that hold are reported). Nodes are swept in ``node_order``; sweeps
repeat until one makes no split. It terminates: every split makes two non-empty nodes out
of one, and there are at most as many nodes as exemplars.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.special import kolmogi

from services.planner.fsa.construction import FsaGraph

#: criterion names, in the paper's order (a), (b), (c)
FRAMES, SUCCESSORS, LENGTHS = "frames", "successors", "lengths"
#: partitions evaluated per numpy batch
_BATCH = 2048


@dataclass(frozen=True)
class KsTest:
    """A two-sample Kolmogorov-Smirnov test: ``G = sup_x |F_in(x) - F_out(x)|``,
    ``z = G sqrt(n_in n_out / (n_in + n_out))``, rejected when ``z > critical``."""

    statistic: float
    z: float
    critical: float
    n_in: int
    n_out: int

    @property
    def rejects(self) -> bool:
        return self.z > self.critical


def ks_critical_value(alpha: float) -> float:
    """``K_alpha``: the (1 - alpha) quantile of the Kolmogorov distribution (1.3581 at 0.05)."""
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    return float(kolmogi(alpha))


def ks_two_sample(lengths_in: np.ndarray, lengths_out: np.ndarray, *, alpha: float) -> KsTest:
    """The KS test of two samples (n,) and (m,) (see :class:`KsTest`)."""
    a = np.sort(np.asarray(lengths_in, dtype=float))
    b = np.sort(np.asarray(lengths_out, dtype=float))
    if a.size == 0 or b.size == 0:
        raise ValueError("the KS test needs two non-empty samples")
    grid = np.concatenate([a, b])
    f_in = np.searchsorted(a, grid, side="right") / a.size
    f_out = np.searchsorted(b, grid, side="right") / b.size
    g = float(np.max(np.abs(f_in - f_out)))
    z = g * math.sqrt(a.size * b.size / (a.size + b.size))
    return KsTest(statistic=g, z=z, critical=ks_critical_value(alpha), n_in=int(a.size), n_out=int(b.size))


@dataclass(frozen=True)
class Split:
    """One node split: ``node`` became ``into[0]`` (exemplars ``E_in``, parents ``p_in``) and
    ``into[1]`` (``E_out``, ``p_out``) because of ``criteria``."""

    node: str
    into: tuple[str, str]
    criteria: tuple[str, ...]
    p_in: tuple[str, ...]
    p_out: tuple[str, ...]
    frames_in: tuple[str, ...]
    frames_out: tuple[str, ...]
    successors_in: tuple[str, ...]
    successors_out: tuple[str, ...]
    ks: KsTest

    def describe(self) -> str:
        """One line: what split, into what, and why."""
        why = []
        if FRAMES in self.criteria:
            why.append(f"frames {{{', '.join(self.frames_in)}}} vs {{{', '.join(self.frames_out)}}}")
        if SUCCESSORS in self.criteria:
            why.append(f"successors {{{', '.join(self.successors_in)}}} vs {{{', '.join(self.successors_out)}}}")
        if LENGTHS in self.criteria:
            why.append(f"lengths KS z {self.ks.z:.2f} > {self.ks.critical:.2f} (G {self.ks.statistic:.2f})")
        return (
            f"{self.node} -> {self.into[0]} (parents {', '.join(self.p_in)}; {self.ks.n_in} exemplars) + "
            f"{self.into[1]} (parents {', '.join(self.p_out)}; {self.ks.n_out} exemplars): {'; '.join(why)}"
        )


def _partitions(p: int) -> Iterator[tuple[int, ...]]:
    """Index sets ``P_in`` of the parent partitions, in the order of the module docstring."""
    for size in range(1, p // 2 + 1):
        for combo in itertools.combinations(range(p), size):
            if 2 * size == p and combo[0] != 0:
                continue
            yield combo


def find_split(graph: FsaGraph, node: str, *, alpha: float, max_partitions: int = 1 << 16) -> Split | None:
    """The first split of ``node`` a criterion calls for (see the module docstring), or None.

    At most ``max_partitions`` partitions are examined (all of them up to 17 parents).
    """
    parents = graph.parents(node)
    p = len(parents)
    if p < 2:
        return None
    members = graph.members[node]
    parent_index = {n: j for j, n in enumerate(parents)}
    frames = sorted({graph.exemplars[k].frame_name for k in members})
    succ = list(dict.fromkeys(graph.next(k) for k in members))
    lengths = sorted({graph.exemplars[k].length for k in members})
    frame_of = np.zeros((p, len(frames)), dtype=np.int64)
    succ_of = np.zeros((p, len(succ)), dtype=np.int64)
    hist = np.zeros((p, len(lengths)), dtype=np.int64)
    for k in members:
        j = parent_index[graph.prev(k)]
        e = graph.exemplars[k]
        frame_of[j, frames.index(e.frame_name)] += 1
        succ_of[j, succ.index(graph.next(k))] += 1
        hist[j, lengths.index(e.length)] += 1
    counts = hist.sum(axis=1)
    total_hist = hist.sum(axis=0)
    critical = ks_critical_value(alpha)

    combos = itertools.islice(_partitions(p), max_partitions)
    while batch := list(itertools.islice(combos, _BATCH)):
        mask = np.zeros((len(batch), p), dtype=np.int64)
        for row, combo in enumerate(batch):
            mask[row, list(combo)] = 1
        rest = 1 - mask
        frames_disjoint = ~np.any(((mask @ frame_of) > 0) & ((rest @ frame_of) > 0), axis=1)
        succ_disjoint = ~np.any(((mask @ succ_of) > 0) & ((rest @ succ_of) > 0), axis=1)
        n_in = mask @ counts
        n_out = counts.sum() - n_in
        h_in = mask @ hist
        cdf_in = np.cumsum(h_in, axis=1) / n_in[:, None]
        cdf_out = np.cumsum(total_hist[None, :] - h_in, axis=1) / n_out[:, None]
        g = np.max(np.abs(cdf_in - cdf_out), axis=1)
        z = g * np.sqrt(n_in * n_out / (n_in + n_out))
        lengths_differ = z > critical
        hits = np.flatnonzero(frames_disjoint | succ_disjoint | lengths_differ)
        if hits.size == 0:
            continue
        row = int(hits[0])
        chosen = set(batch[row])
        criteria = tuple(
            name for name, flag in ((FRAMES, frames_disjoint), (SUCCESSORS, succ_disjoint), (LENGTHS, lengths_differ)) if flag[row]
        )
        in_rows, out_rows = mask[row].astype(bool), rest[row].astype(bool)
        return Split(
            node=node,
            into=(f"{node}-A", f"{node}-B"),
            criteria=criteria,
            p_in=tuple(parents[j] for j in range(p) if j in chosen),
            p_out=tuple(parents[j] for j in range(p) if j not in chosen),
            frames_in=tuple(f for i, f in enumerate(frames) if frame_of[in_rows, i].sum() > 0),
            frames_out=tuple(f for i, f in enumerate(frames) if frame_of[out_rows, i].sum() > 0),
            successors_in=tuple(s for i, s in enumerate(succ) if succ_of[in_rows, i].sum() > 0),
            successors_out=tuple(s for i, s in enumerate(succ) if succ_of[out_rows, i].sum() > 0),
            ks=KsTest(statistic=float(g[row]), z=float(z[row]), critical=critical, n_in=int(n_in[row]), n_out=int(n_out[row])),
        )
    return None


def apply_split(graph: FsaGraph, split: Split) -> FsaGraph:
    """The graph with ``split.node`` replaced by its two halves (A in its place, B after it)."""
    a, b = split.into
    p_in = set(split.p_in)
    node_of = list(graph.node_of)
    for k in graph.members[split.node]:
        node_of[k] = a if graph.prev(k) in p_in else b
    order: list[str] = []
    for n in graph.node_order:
        order.extend((a, b) if n == split.node else (n,))
    return graph.with_assignment(node_of, order)


def split_nodes(graph: FsaGraph, *, alpha: float = 0.05, max_partitions: int = 1 << 16) -> tuple[FsaGraph, tuple[Split, ...]]:
    """Split nodes until no split applies (see the module docstring); the final graph and every split in order."""
    ks_critical_value(alpha)  # validates alpha
    splits: list[Split] = []
    unsplittable: set[tuple] = set()  # (node, its exemplars with prev and next): the criteria see nothing else
    changed = True
    while changed:
        changed = False
        for node in graph.node_order:
            if node not in graph.members:  # split earlier in this sweep
                continue
            key = (node, tuple((k, graph.prev(k), graph.next(k)) for k in graph.members[node]))
            if key in unsplittable:
                continue
            split = find_split(graph, node, alpha=alpha, max_partitions=max_partitions)
            if split is None:
                unsplittable.add(key)
                continue
            graph = apply_split(graph, split)
            splits.append(split)
            changed = True
    return graph, tuple(splits)
