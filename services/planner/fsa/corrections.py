"""Interactive corrections in the automaton (paper 4.2.4, Algorithm 2 step 6; docs/algorithms.md section 8.8).

Pure logic, no I/O. A correction demonstration (``is_correction``) holds the robot's replay up
to where the person took over (``correction_start_ns``: the stop) and the person's
demonstration of the rest of the task (section 1). It is segmented from scratch with every
other demonstration (the segmenter's job), so its segments are a sequence like any other:
construction puts them in the automaton, node splitting and the transition classifiers see
them as they see a demonstration's. The correction's branch is the transition from the node
where the person took over to the node of the person's first segment; that node's classifier
learns when to take it from the observation at the takeover, the final one of the segment the
stop cut short. What this module works out of the graph and the demonstrations:

- the takeover sample ``t``: the first 10 Hz sample stamped at or after ``correction_start_ns``
  (0 without one: a person's own demonstration flagged as a correction from its start);
- the attach node: the node of the correction's last segment that began before ``t`` (the
  segment running at the takeover; ``start`` when none had begun); the next node: the node of
  the segment after it (``end`` when there is none); the robot's nodes: those of every segment
  that began before ``t``;
- the cut exemplar: that last segment when it reaches the takeover (``end >= t``): a movement
  the stop cut short, or one that runs on into the person's. It stays in the automaton (its
  node, its edges, its final observation as a training example of its node's classifier: the
  observation at which the person took over) but is never run as a skill.

Edge counts made by corrections are counted apart (``FsaEdge.corrections``) so the picture
can draw the corrections' branches as the paper's Figure 14(b) shows them.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping
from dataclasses import dataclass

from schemas import messages as m
from services.planner.fsa.construction import END, START, FsaGraph


@dataclass(frozen=True)
class Attachment:
    """Where one correction attaches (see the module docstring)."""

    demo_id: str
    takeover_sample: int
    attach_node: str
    next_node: str
    robot_nodes: tuple[str, ...]
    cut_exemplar: int | None  #: exemplar index in the graph, None when no segment reaches the takeover
    replay_node: str | None  #: ``Demonstration.correction_node`` (the automaton of the replay that was corrected)

    def describe(self, graph: FsaGraph) -> str:
        cut = ""
        if self.cut_exemplar is not None:
            e = graph.exemplars[self.cut_exemplar]
            cut = f"; segment {e.arm}/{e.segment_index} [{e.start}, {e.end}) cut short"
        was = f" (the replay's node {self.replay_node})" if self.replay_node else ""
        path = " -> ".join((START, *self.robot_nodes))
        return f"{self.demo_id}: the person took over at sample {self.takeover_sample} in node {self.attach_node}{was}, went on to {self.next_node}; robot {path}{cut}"

    def message(self, graph: FsaGraph) -> m.FsaCorrection:
        cut = graph.exemplars[self.cut_exemplar].ref() if self.cut_exemplar is not None else None
        return m.FsaCorrection(
            demo_id=self.demo_id, takeover_sample=self.takeover_sample, attach_node=self.attach_node, next_node=self.next_node,
            robot_nodes=list(self.robot_nodes), cut_exemplar=cut, replay_node=self.replay_node,
        )  # fmt: skip


def takeover_sample(demo: m.Demonstration) -> int:
    """The first sample stamped at or after ``correction_start_ns`` (0 without one)."""
    if demo.correction_start_ns is None:
        return 0
    return bisect.bisect_left(demo.times_ns, demo.correction_start_ns)


def attachments(graph: FsaGraph, demos: Mapping[str, m.Demonstration]) -> tuple[Attachment, ...]:
    """Every correction of the graph (in its demonstration order) and where it attaches."""
    out = []
    for demo_id, seq in zip(graph.demo_ids, graph.sequences):
        demo = demos.get(demo_id)
        if demo is None or not demo.is_correction:
            continue
        t = takeover_sample(demo)
        before = [k for k in seq if graph.exemplars[k].start < t]
        last = before[-1] if before else None
        after = seq[len(before)] if len(before) < len(seq) else None
        out.append(
            Attachment(
                demo_id=demo_id, takeover_sample=t,
                attach_node=graph.node_of[last] if last is not None else START,
                next_node=graph.node_of[after] if after is not None else END,
                robot_nodes=tuple(graph.node_of[k] for k in before),
                cut_exemplar=last if last is not None and graph.exemplars[last].end >= t else None,
                replay_node=demo.correction_node,
            )
        )  # fmt: skip
    return tuple(out)


def correction_edges(graph: FsaGraph, correction_ids: set[str]) -> dict[tuple[str, str], int]:
    """(source, target) -> transitions made by the correction demonstrations ``correction_ids``."""
    counts: dict[tuple[str, str], int] = {}
    for demo_id, seq in zip(graph.demo_ids, graph.sequences):
        if demo_id not in correction_ids or not seq:
            continue
        path = [START, *(graph.node_of[k] for k in seq), END]
        for a, b in zip(path, path[1:]):
            counts[(a, b)] = counts.get((a, b), 0) + 1
    return counts
