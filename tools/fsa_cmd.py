"""`lfd fsa build INPUT... [--variant fsa-basic|fsa-split|fsa-ic|asm] [--alpha A] --out DIR`: the task's FSA offline.

Builds the FSA the planner builds (docs/algorithms.md section 8) from a segmentation and,
when they are at hand, its demonstrations. Each INPUT is one of

- a segmentation JSON: a ``Segmentation`` message, or what ``lfd segment SESSION.mcap --out``
  writes (its ``inputs`` name ``<file>#<demo_id>/<arm>``);
- an ``lfd experiment`` result.json: its ``segmentation``, and the demonstrations (and the
  recorded ``Segmentation`` message) of the session MCAP it names, if that file exists;
- a session MCAP: its recorded demonstrations and its last ``Segmentation``.

The segmentation is the last one given; demonstrations come from every input. Writes
``DIR/fsa.json`` (a ``TaskFSA``: every node's ``skill`` the motion category it came from,
``left/3``), ``DIR/fsa.dot`` and ``DIR/fsa.svg`` (Graphviz ``dot``; the Debian ``graphviz``
package, which ``deploy/setup.sh`` installs), and with demonstrations ``DIR/skills.json``: the
skill library the FSA runs (every node's exemplars with their trajectories, frames, frame
poses at the demonstration's start, first and final observation features). Prints every
split with its criterion. A segmentation alone gives the structure; the transition
classifiers need the demonstrations. ``fsa-ic`` keeps the corrections in (where each attaches
is printed and its branch drawn red and dashed, docs/algorithms.md section 8.8); the other
variants leave them out. Exit 0 on success, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

from schemas import messages as m

VARIANTS = ("fsa-basic", "fsa-split", "fsa-ic", "asm")


class FsaInputError(Exception):
    """An input that is not a segmentation, a result or a session; the message says why."""


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    build = sub.add_parser("build", help="build, split, draw and save the FSA of a segmentation")
    build.add_argument("inputs", nargs="+", type=Path, metavar="INPUT", help="segmentation JSON, experiment result.json or session .mcap")
    build.add_argument("--variant", choices=VARIANTS, default="fsa-split", help="which automaton (default fsa-split)")
    build.add_argument("--alpha", type=float, default=0.05, help="significance level of the segment-length KS test (default 0.05)")
    build.add_argument("--min-segment-samples", type=int, default=3, help="shorter segments are dropped, as the planner does (default 3)")
    build.add_argument("--keep-unframed", action="store_true",
                       help="keep demonstrations with a segment without a frame (the planner leaves them out, as Algorithm 1 does)")
    build.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    build.add_argument("-v", "--verbose", action="store_true", help="debug logging")


# --------------------------------------------------------------------------- inputs


def _segmentation_from_entries(entries: Sequence[dict], *, request_id: str, stamp_ns: int = 0) -> m.Segmentation:
    demos = [
        m.DemoSegmentation(demo_id=e["demo_id"], arm=e["arm"], labels=list(e.get("labels", [])), segments=[m.Segment(**s) for s in e["segments"]])
        for e in entries
    ]
    return m.Segmentation(
        stamp_ns=stamp_ns, request_id=request_id, demos=demos, seed=0, chains=0, iterations=0, log_probability=0.0, chain_log_probabilities=[]
    )


def _lfd_segment_entries(doc: dict) -> list[dict]:
    out = []
    for entry in doc["inputs"]:
        source, sep, stream = str(entry["file"]).rpartition("#")
        demo_id, _, arm = stream.rpartition("/")
        if not sep or arm not in m.ARMS or not demo_id:
            raise FsaInputError(
                f"input {entry['file']!r} is not a demonstration stream (<file>#<demo_id>/<arm>): segment a session, not a matrix file"
            )
        out.append({"demo_id": demo_id, "arm": arm, "labels": entry.get("labels", []), "segments": entry["segments"]})
    return out


def read_session(path: Path) -> tuple[m.Segmentation | None, list[m.Demonstration]]:
    """The last recorded segmentation and every recorded demonstration of a session MCAP."""
    from schemas import topics as T
    from services.recording import RecordingError, read_recording

    try:
        recording = read_recording(path)
    except (RecordingError, OSError) as exc:
        raise FsaInputError(f"{path}: {exc}") from None
    segmentation = None
    demos: dict[str, m.Demonstration] = {}
    for msg in recording.messages:
        if msg.topic == T.SEGMENTATION.key:
            segmentation = m.Segmentation.model_validate_json(msg.data)
        elif msg.topic == T.DEMONSTRATION.key:
            demo = m.Demonstration.model_validate_json(msg.data)
            demos.pop(demo.demo_id, None)
            demos[demo.demo_id] = demo
    return segmentation, list(demos.values())


def read_input(path: Path) -> tuple[m.Segmentation | None, list[m.Demonstration]]:
    """The segmentation (if any) and demonstrations one INPUT holds (see the module docstring)."""
    if path.suffix.lower() == ".mcap":
        return read_session(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise FsaInputError(f"{path}: cannot read it as JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise FsaInputError(f"{path}: not a segmentation, an experiment result or a session")
    if "demos" in doc and "request_id" in doc:
        try:
            return m.Segmentation.model_validate(doc), []
        except ValueError as exc:
            raise FsaInputError(f"{path}: not a valid Segmentation message: {exc}") from None
    if "inputs" in doc:
        return _segmentation_from_entries(_lfd_segment_entries(doc), request_id=path.stem), []
    if "segmentation" in doc:
        recorded, demos = None, []
        mcap = Path(str(doc.get("mcap", "")))
        if doc.get("mcap") and mcap.is_file():
            recorded, demos = read_session(mcap)
        from_result = _segmentation_from_entries(doc["segmentation"], request_id=str(doc.get("session", path.stem)))
        if recorded is not None and _same_segments(recorded, from_result):
            return recorded, demos  # the recorded message: also the object poses at each demonstration's start
        return from_result, demos
    raise FsaInputError(f"{path}: no 'demos', 'inputs' or 'segmentation': not a segmentation, an experiment result or a session")


def _same_segments(a: m.Segmentation, b: m.Segmentation) -> bool:
    def key(s: m.Segmentation) -> list:
        return [(d.demo_id, d.arm, [(x.start, x.end, x.label, x.frame) for x in d.segments]) for d in s.demos]

    return key(a) == key(b)


# --------------------------------------------------------------------------- outputs


def skill_library(learned, demos: dict[str, m.Demonstration], segmentation: m.Segmentation) -> dict:
    """The exemplars every node runs, with what the executor and the classifiers need of them."""
    from services.planner.fsa.construction import NO_FRAME

    graph, obs = learned.graph, learned.observations
    nodes: dict[str, list[dict]] = {}
    for node in graph.node_order:
        rows = []
        for k in graph.members[node]:
            e = graph.exemplars[k]
            demo = demos[e.demo_id]
            t0 = demo.times_ns[e.start]
            starts = segmentation.object_poses_at_start.get(e.demo_id) or demo.first_seen_object_poses()
            frame_pose = starts.get(e.frame) if e.frame_name not in (NO_FRAME, m.TORSO_FRAME) else None
            rows.append({
                "demo_id": e.demo_id, "arm": e.arm, "segment_index": e.segment_index, "skill": e.skill, "frame": e.frame,
                "start": e.start, "end": e.end,
                "times_s": [(t - t0) * 1e-9 for t in demo.times_ns[e.start:e.end]],
                "trajectory": getattr(demo, e.arm)[e.start:e.end],
                "frame_pose_at_demo_start": frame_pose.as_list() if frame_pose is not None else None,
                "first_observation": obs.first[k].tolist(), "final_observation": obs.final[k].tolist(),
            })  # fmt: skip
        nodes[node] = rows
    return {
        "segmentation_id": learned.segmentation_id,
        "objects": list(learned.space.object_names),
        "features": learned.space.config.model_dump(),
        "nodes": nodes,
    }


def render_svg(dot_path: Path, svg_path: Path) -> str | None:
    """Run Graphviz; None on success, else why not."""
    dot = shutil.which("dot")
    if dot is None:
        return "Graphviz 'dot' is not installed (apt-get install graphviz; deploy/setup.sh does it)"
    done = subprocess.run([dot, "-Tsvg", str(dot_path), "-o", str(svg_path)], capture_output=True, text=True)
    return None if done.returncode == 0 else f"dot failed: {done.stderr.strip()}"


def write_fsa_outputs(
    segmentation: m.Segmentation,
    demos: Sequence[m.Demonstration],
    *,
    variant: str,
    alpha: float,
    out_dir: Path,
    min_segment_samples: int = 3,
    require_framed: bool = True,
) -> dict:
    """Build the FSA and write fsa.json, fsa.dot, fsa.svg (and skills.json with demonstrations)
    into ``out_dir``; returns a summary (node and edge counts, splits, files)."""
    from services.planner.fsa.export import to_dot
    from services.planner.fsa.learned import learn_fsa

    by_id = {d.demo_id: d for d in demos}
    in_segmentation = {e.demo_id for e in segmentation.demos}
    have_demos = bool(in_segmentation) and in_segmentation <= set(by_id)
    corrections = [] if variant == "fsa-ic" else [d.demo_id for d in demos if d.is_correction]
    split = variant in ("fsa-split", "fsa-ic")
    learned = learn_fsa(
        segmentation, by_id if have_demos else None, split=split, alpha=alpha,
        min_segment_samples=min_segment_samples, exclude=corrections, require_framed=require_framed,
    )  # fmt: skip
    fsa = learned.to_message(variant=variant, fsa_id=f"{variant}:{segmentation.request_id}", stamp_ns=segmentation.stamp_ns,  # type: ignore[arg-type]
                             all_transitions=variant == "asm")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "fsa.json").write_text(fsa.model_dump_json(indent=1))
    title = (
        f"{variant}: {len(learned.graph.sequences)} demonstrations, {len(fsa.nodes) - 2} nodes"
        + (f", {len(learned.splits)} splits (alpha {alpha:g})" if split else "")
        + (f", {len(learned.corrections)} corrections" if learned.corrections else "")
    )
    (out_dir / "fsa.dot").write_text(to_dot(fsa, title=title))
    files = ["fsa.json", "fsa.dot"]
    svg_problem = render_svg(out_dir / "fsa.dot", out_dir / "fsa.svg")
    if svg_problem is None:
        files.append("fsa.svg")
    if learned.trained:
        (out_dir / "skills.json").write_text(json.dumps(skill_library(learned, by_id, segmentation), indent=1))
        files.append("skills.json")
    return {
        "variant": variant,
        "fsa_id": fsa.fsa_id,
        "demonstrations": len(learned.graph.sequences),
        "nodes": len(fsa.nodes) - 2,
        "edges": sum(e.count > 0 for e in fsa.edges),
        "left_out": dict(learned.left_out),
        "nodes_before_splitting": len(learned.basic.node_order),
        # how far from a chain: nodes (start included) with several successors, nodes with several parents
        "branching_nodes": [n for n in ("start", *learned.graph.node_order) if len(learned.graph.children(n)) > 1],
        "merging_nodes": [n for n in learned.graph.node_order if len(learned.graph.parents(n)) > 1],
        "splits": [{"node": s.node, "into": list(s.into), "criteria": list(s.criteria), "line": s.describe()} for s in learned.splits],
        "classifiers": sorted(learned.classifiers) if learned.classifiers is not None else None,
        "corrections": [a.describe(learned.graph) for a in learned.corrections],
        "out_dir": str(out_dir),
        "files": files,
        "svg_problem": svg_problem,
    }


def run(args: argparse.Namespace) -> int:
    from services.planner.errors import PlannerError

    try:
        segmentation, demos = None, []
        for path in args.inputs:
            seg, found = read_input(path)
            segmentation = seg or segmentation
            demos.extend(found)
        if segmentation is None:
            raise FsaInputError("no segmentation in the inputs (a session needs a recorded Segmentation)")
        summary = write_fsa_outputs(
            segmentation, demos, variant=args.variant, alpha=args.alpha, out_dir=args.out, min_segment_samples=args.min_segment_samples,
            require_framed=not args.keep_unframed,
        )
    except (FsaInputError, PlannerError, ValueError) as exc:
        print(f"lfd fsa build: {exc}", file=sys.stderr)
        return 2
    print(f"{summary['variant']}: {summary['demonstrations']} demonstrations, {summary['nodes_before_splitting']} nodes before "
          f"splitting, {summary['nodes']} after, {summary['edges']} transitions")
    for demo_id, why in summary["left_out"].items():
        print(f"  left out {demo_id}: {why}")
    for split in summary["splits"]:
        print(f"  split {split['line']}")
    for line in summary["corrections"]:
        print(f"  correction {line}")
    if summary["variant"] != "asm":
        shape = "a linear chain" if not summary["branching_nodes"] and not summary["merging_nodes"] else (
            f"branches at {', '.join(summary['branching_nodes']) or 'none'}; merges at {', '.join(summary['merging_nodes']) or 'none'}"
        )
        print(f"  shape: {shape}")
    if summary["classifiers"] is None:
        print("  no demonstrations in the inputs: structure only, no classifiers (give the session MCAP or the experiment result)")
    else:
        print(f"  transition classifiers at: {', '.join(summary['classifiers']) or 'none (every node has one successor)'}")
    if summary["svg_problem"]:
        print(f"lfd fsa build: no fsa.svg: {summary['svg_problem']}", file=sys.stderr)
    print(f"  wrote {', '.join(summary['files'])} in {summary['out_dir']}")
    return 0
