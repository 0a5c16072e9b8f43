"""The learned FSA as a ``TaskFSA`` message, a JSON document and a Graphviz drawing (docs/algorithms.md section 8.7).

Pure logic, no I/O (``lfd fsa build`` writes the files and runs Graphviz). Nodes are named
by arm, label and split suffix (``left-3``, ``left-3-A``, ``left-3-A-B``), as in the paper's
Figures 13 and 14; each node's ``skill`` is the motion category it came from (``left/3``),
its ``frame`` the most common frame of its exemplars (ties: the first in name order; None
when that is 'none'), its ``exemplars`` the segments it runs. Edges carry how many times the
demonstrations made that transition.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Mapping, Sequence

from schemas import messages as m
from services.planner.fsa.construction import END, NO_FRAME, START, FsaGraph
from services.planner.fsa.splitting import Split


def node_frame(frames: Mapping[str, int]) -> str | None:
    """The most common frame (ties: first by name); None when it is 'none' or there is none."""
    if not frames:
        return None
    best = sorted(frames.items(), key=lambda kv: (-kv[1], kv[0]))[0][0]
    return None if best == NO_FRAME else best


def split_message(split: Split) -> m.FsaSplit:
    return m.FsaSplit(
        node=split.node, into=list(split.into), criteria=list(split.criteria), p_in=list(split.p_in), p_out=list(split.p_out),
        frames_in=list(split.frames_in), frames_out=list(split.frames_out), successors_in=list(split.successors_in),
        successors_out=list(split.successors_out), ks_statistic=split.ks.statistic, ks_z=split.ks.z,
        ks_critical=split.ks.critical, n_in=split.ks.n_in, n_out=split.ks.n_out,
    )  # fmt: skip


def task_fsa(
    graph: FsaGraph,
    *,
    variant: m.SequencingMethod,
    fsa_id: str,
    stamp_ns: int,
    splits: Sequence[Split] = (),
    alpha: float | None = None,
    segmentation_id: str | None = None,
    objects: Sequence[str] = (),
    classifier_examples: Mapping[str, int] | None = None,
    all_transitions: bool = False,
    left_out: Mapping[str, str] | None = None,
    corrections: Sequence[m.FsaCorrection] = (),
    correction_counts: Mapping[tuple[str, str], int] | None = None,
) -> m.TaskFSA:
    """The graph as a :class:`~schemas.messages.TaskFSA`. ``all_transitions`` (the associative
    skill memory) adds every transition the method allows, unobserved ones with count 0;
    ``correction_counts``: (source, target) -> how many of an edge's transitions corrections made."""
    examples = dict(classifier_examples or {})
    nodes = [m.FsaNode(node_id=START)]
    details: dict[str, m.FsaNodeDetail] = {}
    for node in graph.node_order:
        members = graph.members[node]
        arm, label = graph.node_category(node)
        frames = Counter(graph.exemplars[k].frame_name for k in members)
        frames_sorted = dict(sorted(frames.items()))
        nodes.append(
            m.FsaNode(
                node_id=node, skill=f"{arm}/{label}", frame=node_frame(frames_sorted), exemplars=[graph.exemplars[k].ref() for k in members]
            )
        )
        details[node] = m.FsaNodeDetail(
            arm=arm, label=label, frames=frames_sorted, lengths=[graph.exemplars[k].length for k in members],
            classifier_examples=examples.get(node, 0),
        )  # fmt: skip
    nodes.append(m.FsaNode(node_id=END))
    counts = dict(graph.edges)
    if all_transitions:
        for a in (START, *graph.node_order):
            for b in (*graph.node_order, END):
                counts.setdefault((a, b), 0)
    by_corrections = dict(correction_counts or {})
    edges = [m.FsaEdge(source=a, target=b, count=c, corrections=by_corrections.get((a, b), 0)) for (a, b), c in counts.items()]
    return m.TaskFSA(
        stamp_ns=stamp_ns, fsa_id=fsa_id, variant=variant, nodes=nodes, edges=edges, start=START, end=END,
        segmentation_id=segmentation_id, alpha=alpha, objects=list(objects), details=details,
        splits=[split_message(s) for s in splits], demonstrations=list(graph.demo_ids), left_out=dict(left_out or {}),
        corrections=list(corrections),
    )  # fmt: skip


def _quote(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def to_dot(fsa: m.TaskFSA, *, title: str | None = None) -> str:
    """Graphviz DOT text of ``fsa``: one box per node (its name, frames with exemplar counts,
    classifier), start and end as circles, edges labelled with their counts (unobserved
    transitions of the associative skill memory are left out of the drawing). Transitions
    only corrections made are the corrections' branches (Figure 14(b)): drawn red and
    dashed; an edge some corrections also made says how many, and a node where a person
    took over says who."""
    lines = [
        f"digraph {_quote(fsa.fsa_id)} {{",
        '  rankdir=TB; fontname="Helvetica";',
        '  node [shape=box, style="rounded", fontname="Helvetica", fontsize=11];',
        '  edge [fontname="Helvetica", fontsize=10];',
    ]
    if title:
        lines.append(f"  labelloc=t; label={_quote(title)};")
    for node in fsa.nodes:
        if node.node_id in (fsa.start, fsa.end):
            lines.append(f'  {_quote(node.node_id)} [shape=circle, style="filled", fillcolor="#dddddd", label={_quote(node.node_id)}];')
            continue
        detail = fsa.details.get(node.node_id)
        text = node.node_id
        takers = [c.demo_id for c in fsa.corrections if c.attach_node == node.node_id]
        if detail is not None:
            text += "\\n" + ", ".join(f"{f} {n}" for f, n in detail.frames.items())
            if detail.classifier_examples:
                text += f"\\nclassifier: {detail.classifier_examples} examples"
            if takers:
                text += f"\\ncorrected here: {', '.join(takers)}"
        elif node.skill:
            text += f"\\n{node.skill}" + (f" @ {node.frame}" if node.frame else "")
        text = text.replace('"', "'")
        lines.append(f'  {_quote(node.node_id)} [label="{text}"];')
    for edge in fsa.edges:
        if edge.count == 0:
            continue
        if edge.corrections == edge.count:
            style = f'label={_quote(f"{edge.count} (correction)")}, color="#d62728", fontcolor="#d62728", style=dashed'
        elif edge.corrections:
            style = f"label={_quote(f'{edge.count} ({edge.corrections} by corrections)')}"
        else:
            style = f"label={_quote(str(edge.count))}"
        lines.append(f"  {_quote(edge.source)} -> {_quote(edge.target)} [{style}];")
    lines.append("}")
    return "\n".join(lines) + "\n"
