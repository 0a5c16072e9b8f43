"""Algorithm 2, step 4 (paper 4.2.2): BuildFSM, SemanticSplit, TrainClassifiers, as one learned FSA.

Pure logic, no I/O. :func:`learn_fsa` builds the baseline automaton from a segmentation
(:mod:`.construction`), splits its nodes (:mod:`.splitting`, unless asked not to) and, given
the demonstrations, computes every exemplar's first and final observation features
(:mod:`.observation`) and trains the transition classifiers (:mod:`.classifier`); the
corrections among them are located in the automaton (:mod:`.corrections`: where each
attaches, the segment its takeover cut short). Without demonstrations it is the structure
alone (``lfd fsa build`` of a segmentation JSON).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

from schemas import messages as m
from services.planner.fsa.classifier import ExemplarObservations, NearestNeighbour, exemplar_observations, transition_classifiers
from services.planner.fsa.construction import FsaGraph, build_fsa, fully_framed, ordered_exemplars
from services.planner.fsa.corrections import Attachment, attachments, correction_edges
from services.planner.fsa.export import task_fsa
from services.planner.fsa.observation import FeatureConfig, FeatureSpace, common_objects
from services.planner.fsa.splitting import Split, split_nodes


@dataclass(frozen=True)
class LearnedFsa:
    """The automaton, how it came about, and (with demonstrations) its classifiers."""

    basic: FsaGraph  #: before node splitting
    graph: FsaGraph  #: the automaton that is run (``basic`` when not split)
    splits: tuple[Split, ...]
    alpha: float | None  #: None when not split
    segmentation_id: str
    left_out: Mapping[str, str] = field(default_factory=dict)  #: demo id -> why it is not in the automaton
    space: FeatureSpace | None = None
    observations: ExemplarObservations | None = None
    classifiers: Mapping[str, NearestNeighbour] | None = None
    corrections: tuple[Attachment, ...] = ()  #: where each correction in the automaton attaches

    @property
    def trained(self) -> bool:
        return self.classifiers is not None

    @property
    def cut_exemplars(self) -> frozenset[int]:
        """Exemplars a correction's takeover cut short: never run as skills."""
        return frozenset(a.cut_exemplar for a in self.corrections if a.cut_exemplar is not None)

    def to_message(self, *, variant: m.SequencingMethod, fsa_id: str, stamp_ns: int, all_transitions: bool = False) -> m.TaskFSA:
        examples = {node: len(c.labels) for node, c in (self.classifiers or {}).items()}
        return task_fsa(
            self.graph, variant=variant, fsa_id=fsa_id, stamp_ns=stamp_ns, splits=self.splits, alpha=self.alpha,
            segmentation_id=self.segmentation_id, objects=self.space.object_names if self.space else (),
            classifier_examples=examples, all_transitions=all_transitions, left_out=self.left_out,
            corrections=[a.message(self.graph) for a in self.corrections],
            correction_counts=correction_edges(self.graph, {a.demo_id for a in self.corrections}),
        )  # fmt: skip


def learn_fsa(
    segmentation: m.Segmentation,
    demos: Mapping[str, m.Demonstration] | None,
    *,
    split: bool,
    alpha: float = 0.05,
    features: FeatureConfig = FeatureConfig(),
    min_segment_samples: int = 3,
    exclude: Iterable[str] = (),
    require_framed: bool = True,
    max_partitions: int = 1 << 16,
) -> LearnedFsa:
    """See the module docstring; ``exclude``: demonstration ids left out (corrections, by
    default); ``require_framed``: only fully framed demonstrations
    (:func:`~services.planner.fsa.construction.fully_framed`)."""
    per_demo = ordered_exemplars(segmentation, min_segment_samples=min_segment_samples, exclude=exclude)
    per_demo, left_out = fully_framed(per_demo) if require_framed else (per_demo, {})
    basic = build_fsa(per_demo)
    graph, splits = split_nodes(basic, alpha=alpha, max_partitions=max_partitions) if split else (basic, ())
    learned = LearnedFsa(
        basic=basic, graph=graph, splits=splits, alpha=alpha if split else None, segmentation_id=segmentation.request_id,
        left_out=left_out,
    )  # fmt: skip
    if demos is None:
        return learned
    space = FeatureSpace(common_objects([demos[d] for d in graph.demo_ids if d in demos]), features)
    observations = exemplar_observations(graph, demos, space)
    return replace(
        learned, space=space, observations=observations, classifiers=transition_classifiers(graph, observations),
        corrections=attachments(graph, demos),
    )  # fmt: skip
