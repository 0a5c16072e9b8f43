"""Transition classifiers and exemplar choice (paper 4.2.2-4.2.3, docs/algorithms.md sections 8.4-8.5).

Pure logic, no I/O. Nearest neighbours in the feature space of :mod:`.observation`, with
scipy's :class:`~scipy.spatial.cKDTree`: exact Euclidean search, already a dependency of the
project (scikit-learn would add a large one for a 1-NN), no fitted state beyond the tree, and
deterministic. Ties are broken by training order, never by the tree's traversal: every query
ranks by (distance, training index).

- Transition classifier of a node with several successors: its exemplars' *final*
  observations, each labelled with the node that followed it (``end`` after a
  demonstration's last segment). The start node's: each demonstration's *first*
  observation (the first sample of its first segment), labelled with its first node.
  A new observation goes to the label of its nearest training example; every label's
  nearest distance is reported. In the torso frame (the paper's), or, with the features'
  ``classifier_frame = 'node'``, relative to the object the node's segments are framed in
  (:func:`classifier_frames`).
- Exemplar choice at a node: the exemplar whose first observation is nearest to the current
  one, among those that can run now (the caller says which) and entered the node from the
  node the replay comes from; only when none of those can run, among all of the node's. Where
  the observation cannot tell exemplars apart (first observations within ``tie`` feature units
  of the nearest), one after which its demonstration moved on is taken before one that its
  demonstration repeated (docs/algorithms.md section 8.5).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from schemas import messages as m
from services.planner.errors import FsaError
from services.planner.fsa.construction import START, FsaGraph
from services.planner.fsa.observation import FeatureSpace, Observation, demo_observation


@dataclass(frozen=True)
class LabelDistance:
    """The nearest training example of one label: its distance (feature units) and index."""

    label: str
    distance: float
    index: int


class NearestNeighbour:
    """1-NN over labelled points (N, D); labels in first-appearance order."""

    def __init__(self, points: np.ndarray, labels: Sequence[str]) -> None:
        points = np.asarray(points, dtype=float)
        if points.ndim != 2 or points.shape[0] == 0 or points.shape[0] != len(labels):
            raise FsaError(f"a nearest-neighbour classifier needs (N, D) points with N labels, got {points.shape} and {len(labels)}")
        self.points = points
        self.labels = tuple(labels)
        self.tree = cKDTree(points)

    @property
    def dim(self) -> int:
        return int(self.points.shape[1])

    def ranked(self, x: np.ndarray) -> list[tuple[float, int]]:
        """(distance, training index) of every point, nearest first (ties: training order)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (self.dim,):
            raise FsaError(f"observation has {x.shape} features, the classifier {self.dim}")
        n = len(self.labels)
        dist, idx = self.tree.query(x, k=n)
        dist, idx = np.atleast_1d(dist), np.atleast_1d(idx)
        return sorted(zip(map(float, dist), map(int, idx)))

    def per_label(self, x: np.ndarray) -> tuple[LabelDistance, ...]:
        """The nearest example of every label, in label order (first appearance in training)."""
        best: dict[str, LabelDistance] = {}
        for dist, i in self.ranked(x):
            label = self.labels[i]
            if label not in best:
                best[label] = LabelDistance(label, dist, i)
        order = dict.fromkeys(self.labels)
        return tuple(best[label] for label in order)

    def classify(self, x: np.ndarray) -> tuple[str, tuple[LabelDistance, ...]]:
        """The label of the nearest example, and every label's nearest distance."""
        per = self.per_label(x)
        dist, i = self.ranked(x)[0]
        return self.labels[i], per


@dataclass(frozen=True)
class ExemplarObservations:
    """(N, D) first and final observation features of every exemplar of a graph, and (M, D)
    first observation features of every demonstration (rows in ``graph.sequences`` order);
    ``final_in`` ((arm, frame object) -> (N, D)): the final observations with that arm's tool and
    the objects relative to that object, for the classifiers that see them so (``frames``: node
    -> its (arm, frame object), :func:`classifier_frames`)."""

    first: np.ndarray
    final: np.ndarray
    demo_first: np.ndarray
    frames: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    final_in: Mapping[tuple[str, str], np.ndarray] = field(default_factory=dict)


def classifier_frames(graph: FsaGraph, space: FeatureSpace) -> dict[str, tuple[str, str]]:
    """Node -> (its arm, the object) its transition classifier sees the arm's tool and the
    objects relative to, for the nodes with several successors when the features'
    ``classifier_frame`` is ``'node'``: the object frame most of the node's exemplars are framed
    in (ties: name order); a node none of whose exemplars has an object of the layout as frame
    keeps the torso (absent here).

    Why: where a node's outcome depends on where things are relative to the object the skill
    works on (the peg in the hole or beside it), the torso frame mixes that small difference
    with how far the object stands from where it stood in each demonstration, which is larger."""
    if space.config.classifier_frame == "torso":
        return {}
    out: dict[str, tuple[str, str]] = {}
    for node in graph.node_order:
        if len(graph.children(node)) < 2:
            continue
        members = graph.members[node]
        counts = Counter(graph.exemplars[k].frame for k in members if graph.exemplars[k].frame in space.object_names)
        if counts:
            out[node] = (graph.exemplars[members[0]].arm, min(counts, key=lambda name: (-counts[name], name)))
    return out


def exemplar_observations(graph: FsaGraph, demos: Mapping[str, m.Demonstration], space: FeatureSpace) -> ExemplarObservations:
    """Observation features of the graph's exemplars from their demonstrations; :class:`FsaError`
    when a demonstration is missing or shorter than its segments."""

    def obs(demo_id: str, t: int) -> Observation:
        demo = demos.get(demo_id)
        if demo is None:
            raise FsaError(f"demonstration {demo_id} of the segmentation was not received: its observations are needed")
        if not 0 <= t < len(demo.times_ns):
            raise FsaError(f"demonstration {demo_id} has {len(demo.times_ns)} samples; a segment needs sample {t}")
        return demo_observation(demo, t)

    first = space.features_of([obs(e.demo_id, e.start) for e in graph.exemplars])
    finals = [obs(e.demo_id, e.end - 1) for e in graph.exemplars]
    final = space.features_of(finals)
    demo_first = np.stack([first[seq[0]] for seq in graph.sequences])
    frames = classifier_frames(graph, space)
    final_in = {key: space.features_of(finals, frame=key[1], arm=key[0]) for key in sorted(set(frames.values()))}
    return ExemplarObservations(first=first, final=final, demo_first=demo_first, frames=frames, final_in=final_in)


def transition_classifiers(graph: FsaGraph, observations: ExemplarObservations) -> dict[str, NearestNeighbour]:
    """Node (``start`` included) -> its transition classifier, for every node with several successors."""
    out: dict[str, NearestNeighbour] = {}
    if len(graph.children(START)) > 1:
        out[START] = NearestNeighbour(observations.demo_first, [graph.node_of[seq[0]] for seq in graph.sequences])
    for node in graph.node_order:
        if len(graph.children(node)) > 1:
            members = graph.members[node]
            frame = observations.frames.get(node)
            final = observations.final if frame is None else observations.final_in[frame]
            out[node] = NearestNeighbour(final[list(members)], [graph.next(k) for k in members])
    return out


def choose_exemplar(
    graph: FsaGraph,
    node: str,
    x: np.ndarray,
    first: np.ndarray,
    *,
    runnable: Callable[[int], str],
    entered_from: str | None = None,
    edge_only: bool = False,
    tie: float = 0.0,
) -> tuple[int, float, int]:
    """The exemplar of ``node`` whose first observation (rows of ``first``) is nearest to ``x``
    (D,) among those ``runnable`` accepts (it returns ``''`` or the reason it cannot run);
    returns (exemplar index, distance, how many were runnable). :class:`FsaError` when none can run.

    With ``entered_from`` (the node the replay is leaving), the exemplars that followed that
    node in their demonstration come first: a node that merges several visits of one motion
    category (a loop the splitting kept) holds segments that do different things, and the
    edge the replay takes says which of them it is in. The others are chosen from only when
    none of those can run (docs/algorithms.md section 8.5); with ``edge_only``, never (a refused
    exemplar's replacement must be the same visit of the node, not another motion that shares it).

    ``tie`` (feature units, >= 0): the runnable exemplars whose first observation is within
    ``tie`` of the nearest one's are as near as the observation can tell; among them the
    nearest one that was its demonstration's last visit of the node (its demonstration moved on
    after it, :meth:`FsaGraph.returns_to_node`) is taken before the nearest one overall. A
    retry loop's attempts look alike where they begin, and the one after which the
    demonstration moved on is the attempt that worked."""
    members = graph.members[node]
    groups = [members]
    if entered_from is not None:
        came = tuple(k for k in members if graph.prev(k) == entered_from)
        if came and len(came) < len(members):
            groups = [came] if edge_only else [came, members]
    reasons: dict[str, int] = {}
    if not tie >= 0.0:
        raise FsaError(f"the exemplar tie margin must be >= 0, not {tie}")
    for group in groups:
        reasons = {}
        nn = NearestNeighbour(first[list(group)], [str(k) for k in group])
        ranked: list[tuple[float, int]] = []  # the runnable ones, nearest first
        for dist, i in nn.ranked(x):
            k = group[i]
            reason = runnable(k)
            if reason:
                reasons[reason] = reasons.get(reason, 0) + 1
                continue
            ranked.append((dist, k))
        if ranked:
            nearest = ranked[0][0]
            moved_on = [(d, k) for d, k in ranked if d <= nearest + tie and not graph.returns_to_node(k)]
            dist, k = moved_on[0] if moved_on else ranked[0]
            return k, dist, len(ranked)
    detail = "; ".join(f"{n} x {r}" for r, n in reasons.items())
    raise FsaError(f"no exemplar of node {node} can run now ({detail})")

