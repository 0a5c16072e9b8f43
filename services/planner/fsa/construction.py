"""FSA construction (paper 4.2.2, docs/algorithms.md section 8.1): the baseline automaton.

Pure logic, no I/O. From a :class:`~schemas.messages.Segmentation`:

1. Per demonstration, the segments of both arms in time order (by start sample, then arm
   order); an arm switch is a segment break, each arm has its own labels (paper 4.2.1).
   Segments shorter than ``min_segment_samples`` are dropped first (too short to fit a DMP
   on: the same rule as Algorithm 1), and corrections are left out unless asked for. With
   ``require_framed`` (the planner's default) so are demonstrations with a segment without a
   frame, as Algorithm 1 leaves them out, unless no demonstration is fully framed.
2. One node per (arm, label), named ``<arm>-<label>`` (``left-3``); each exemplar (one
   segment) belongs to exactly one node. ``prev(e)`` / ``next(e)`` are the nodes of the
   segments before and after it in its demonstration, ``start`` / ``end`` where there is none.
3. The transition matrix follows from the sequences: an edge ``a -> b`` counts how often a
   segment of node ``a`` is directly followed by one of node ``b`` (the paper's ``T_ab = 1``
   wherever that count is positive), including ``start -> first`` and ``last -> end``.

The automaton is an :class:`FsaGraph`: the exemplars, the demonstrations' sequences of
exemplar indices, and each exemplar's node. Node splitting (:mod:`.splitting`) only changes
the node assignment; edges, parents and children are always derived from the sequences, so
they can never disagree with the exemplars.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

from schemas import messages as m
from services.planner.errors import FsaError

START = "start"
END = "end"
#: frame value of a segment without a coordinate frame (the paper's 'none')
NO_FRAME = "none"


@dataclass(frozen=True)
class Exemplar:
    """One segment of one demonstration: an exemplar of the node it belongs to."""

    demo_id: str
    arm: m.Arm
    segment_index: int  #: position in its DemoSegmentation's segment list
    label: int
    skill: str  #: the segment's skill name (frame-qualified, e.g. ``left/3@red_block``)
    frame: str | None
    start: int  #: first sample (10 Hz), inclusive
    end: int  #: last sample, exclusive

    @property
    def length(self) -> int:
        """Samples (10 Hz) in the segment."""
        return self.end - self.start

    @property
    def category(self) -> str:
        """The motion category: ``<arm>/<label>`` (the node's skill name before any split)."""
        return f"{self.arm}/{self.label}"

    @property
    def frame_name(self) -> str:
        """The frame, ``'none'`` without one (a value of its own for the frame criterion)."""
        return self.frame if self.frame is not None else NO_FRAME

    def ref(self) -> m.ExemplarRef:
        return m.ExemplarRef(demo_id=self.demo_id, arm=self.arm, segment_index=self.segment_index)


def base_node_id(arm: str, label: int) -> str:
    """The node of (arm, label) before any split: ``left-3``."""
    return f"{arm}-{label}"


@dataclass(frozen=True)
class FsaGraph:
    """An FSA over exemplars (see the module docstring). Immutable: splits make new graphs.

    ``sequences[i]`` are the exemplar indices of demonstration ``demo_ids[i]`` in time order;
    ``node_of[k]`` is the node of exemplar ``k``; ``node_order`` lists every node (not start
    and end) in a stable order: first appearance, a split node's A and B in its place.
    """

    demo_ids: tuple[str, ...]
    exemplars: tuple[Exemplar, ...]
    sequences: tuple[tuple[int, ...], ...]
    node_of: tuple[str, ...]
    node_order: tuple[str, ...]

    # ----------------------------------------------------------------- sequence relations

    @cached_property
    def _neighbours(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        prev = [START] * len(self.exemplars)
        nxt = [END] * len(self.exemplars)
        for seq in self.sequences:
            for j, k in enumerate(seq):
                if j > 0:
                    prev[k] = self.node_of[seq[j - 1]]
                if j + 1 < len(seq):
                    nxt[k] = self.node_of[seq[j + 1]]
        return tuple(prev), tuple(nxt)

    def prev(self, k: int) -> str:
        """The node of the segment before exemplar ``k`` in its demonstration, or ``start``."""
        return self._neighbours[0][k]

    def next(self, k: int) -> str:
        """The node of the segment after exemplar ``k`` in its demonstration, or ``end``."""
        return self._neighbours[1][k]

    @cached_property
    def _returns(self) -> tuple[bool, ...]:
        out = [False] * len(self.exemplars)
        for seq in self.sequences:
            later: set[str] = set()
            for k in reversed(seq):
                out[k] = self.node_of[k] in later
                later.add(self.node_of[k])
        return tuple(out)

    def returns_to_node(self, k: int) -> bool:
        """Whether exemplar ``k``'s demonstration comes back to ``k``'s node later (``k`` was not
        its demonstration's last visit of the node: a repetition followed it)."""
        return self._returns[k]

    @cached_property
    def members(self) -> dict[str, tuple[int, ...]]:
        """Node -> its exemplar indices (ascending)."""
        out: dict[str, list[int]] = {n: [] for n in self.node_order}
        for k, node in enumerate(self.node_of):
            out[node].append(k)
        return {n: tuple(v) for n, v in out.items()}

    @cached_property
    def edges(self) -> dict[tuple[str, str], int]:
        """(source, target) -> observed transitions, in first-observed order (start and end included)."""
        counts: dict[tuple[str, str], int] = {}
        for seq in self.sequences:
            if not seq:
                continue
            path = [START, *(self.node_of[k] for k in seq), END]
            for a, b in zip(path, path[1:]):
                counts[(a, b)] = counts.get((a, b), 0) + 1
        return counts

    def parents(self, node: str) -> tuple[str, ...]:
        """Distinct predecessors of ``node``, in first-observed edge order."""
        return tuple(dict.fromkeys(a for (a, b) in self.edges if b == node))

    def children(self, node: str) -> tuple[str, ...]:
        """Distinct successors of ``node``, in first-observed edge order."""
        return tuple(dict.fromkeys(b for (a, b) in self.edges if a == node))

    def node_category(self, node: str) -> tuple[m.Arm, int]:
        """(arm, label) of a node: every exemplar of a node shares them."""
        e = self.exemplars[self.members[node][0]]
        return e.arm, e.label

    def with_assignment(self, node_of: Sequence[str], node_order: Sequence[str]) -> FsaGraph:
        """The same exemplars and sequences with another node assignment."""
        return replace(self, node_of=tuple(node_of), node_order=tuple(node_order))


def ordered_exemplars(
    segmentation: m.Segmentation, *, min_segment_samples: int = 3, exclude: Iterable[str] = ()
) -> dict[str, list[Exemplar]]:
    """Demo id -> its segments of every arm in time order (start sample, then arm order), short
    ones dropped; demonstrations in the segmentation's order, those in ``exclude`` left out."""
    skip = set(exclude)
    out: dict[str, list[Exemplar]] = {}
    for entry in segmentation.demos:
        if entry.demo_id in skip:
            continue
        row = out.setdefault(entry.demo_id, [])
        for index, seg in enumerate(entry.segments):
            if seg.end - seg.start < min_segment_samples:
                continue
            row.append(
                Exemplar(
                    demo_id=entry.demo_id, arm=entry.arm, segment_index=index, label=seg.label, skill=seg.skill,
                    frame=seg.frame, start=seg.start, end=seg.end,
                )
            )
    for row in out.values():
        row.sort(key=lambda e: (e.start, m.ARMS.index(e.arm)))
    return {demo_id: row for demo_id, row in out.items() if row}


def unframed_demonstrations(per_demo: dict[str, list[Exemplar]]) -> dict[str, str]:
    """Demo id -> why it cannot be run end to end (its first segment without a frame), for the
    demonstrations with a segment that has no frame (the rule of Algorithm 1, section 7)."""
    out = {}
    for demo_id, row in per_demo.items():
        e = next((e for e in row if e.frame is None), None)
        if e is not None:
            out[demo_id] = f"segment {e.arm}/{e.segment_index} ({e.skill}) has no frame"
    return out


def fully_framed(per_demo: dict[str, list[Exemplar]]) -> tuple[dict[str, list[Exemplar]], dict[str, str]]:
    """The demonstrations whose every segment has a frame, and the others with why they are left
    out, as Algorithm 1 leaves them out (a path through an unframed segment could not be run in
    a new configuration); all of them, and none left out, when none is fully framed."""
    unframed = unframed_demonstrations(per_demo)
    if len(unframed) == len(per_demo):
        return per_demo, {}
    return {d: row for d, row in per_demo.items() if d not in unframed}, unframed


def build_fsa(per_demo: dict[str, list[Exemplar]]) -> FsaGraph:
    """The baseline FSA of paper 4.2.2: one node per (arm, label) (see the module docstring).

    Raises :class:`FsaError` when there is no segment at all.
    """
    exemplars: list[Exemplar] = []
    sequences: list[tuple[int, ...]] = []
    for row in per_demo.values():
        first = len(exemplars)
        exemplars.extend(row)
        sequences.append(tuple(range(first, len(exemplars))))
    if not exemplars:
        raise FsaError("no segment long enough to be a skill: nothing to build an FSA from")
    node_of = [base_node_id(e.arm, e.label) for e in exemplars]
    return FsaGraph(
        demo_ids=tuple(per_demo),
        exemplars=tuple(exemplars),
        sequences=tuple(sequences),
        node_of=tuple(node_of),
        node_order=tuple(dict.fromkeys(node_of)),
    )


def fsa_from_segmentation(
    segmentation: m.Segmentation, *, min_segment_samples: int = 3, exclude: Iterable[str] = ()
) -> FsaGraph:
    """:func:`build_fsa` of :func:`ordered_exemplars`."""
    return build_fsa(ordered_exemplars(segmentation, min_segment_samples=min_segment_samples, exclude=exclude))
