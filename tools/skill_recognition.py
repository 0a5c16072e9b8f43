"""Score a segmentation against the skills a scripted teacher demonstrated.

A teacher's script names, per step, the skill it belongs to (pick-place, the paper's: reach,
grasp-and-lift, return home, place, return home; the other tasks' in :data:`PAPER_SKILL_FRAMES`).
A demonstration's *phases* are runs of consecutive steps of one skill and one arm, each from
the sim time its first step began to the next phase (the last one to the demonstration's end);
a phase is scored against the segments of its own arm. A phase is *recognised* when the
segment covering most of its samples has the coordinate frame the skill is defined in;
its *coverage* is that segment's share of the phase's samples. Across demonstrations, the
n-th phase is *consistent* when the same skill label covers it in every demonstration.
:func:`score_segmentation` scores every demonstration of a segmentation at once; phases
travel in an experiment's result.json (:func:`phases_to_json`, :func:`phases_from_json`), so a
recorded session can be re-segmented and re-scored offline (``lfd segment SESSION.mcap
--phases result.json``). Pure functions, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: task -> the frame each named skill of its teacher is defined in: pick-place the paper's
#: (section 3.3.1, Figure 6), whiteboard the paper's (3.3.3: the marker box, the "robot"
#: checkbox) with put-back and the seventh demonstration's lift above the head; the others
#: name their objects (peg-in-hole's hole is in the table object, the table's frame is the hole).
PAPER_SKILL_FRAMES: dict[str, dict[str, str]] = {
    "pick-place": {"reach": "red_block", "grasp-and-lift": "red_block", "return home": "torso", "place": "green_block"},
    "whiteboard": {"reach": "holder", "grasp-and-lift": "holder", "draw X": "checkbox_robot", "put back": "holder",
                   "return home": "torso", "lift overhead": "torso"},
    "peg-in-hole": {"reach": "peg", "grasp-and-lift": "peg", "move to hole": "table", "missed insertion": "table",
                    "insert": "table", "return home": "torso"},
    "assembly": {"reach": "leg", "grasp-and-lift": "leg", "pull leg": "leg", "insert": "top", "hold top": "top",
                 "grasp leg top": "top", "screw": "top", "let go": "top", "return home": "torso"},
}


@dataclass(frozen=True)
class Phase:
    """One phase of a demonstration: skill name, [start_ns, end_ns) and the arm that performs
    it (None: any; phases recorded before arms were kept)."""

    skill: str
    start_ns: int
    end_ns: int
    arm: str | None = None


@dataclass(frozen=True)
class PhaseScore:
    skill: str
    expected_frame: str | None
    label: int | None  #: label of the segment covering most of the phase (None: no samples)
    frame: str | None
    coverage: float  #: that segment's share of the phase's samples, 0..1
    recognised: bool


def phases_from_steps(step_starts: list[tuple[int, str] | tuple[int, str, str | None]], end_ns: int) -> list[Phase]:
    """Phases from (stamp_ns, skill) or (stamp_ns, skill, arm) at each step's start, in time
    order; steps whose skill is "" belong to no phase (they end the previous one). A phase
    ends where the skill or the arm changes."""
    phases: list[Phase] = []
    current: tuple[str, int, str | None] | None = None
    for step in step_starts:
        stamp_ns, skill = step[0], step[1]
        arm = step[2] if len(step) > 2 else None  # type: ignore[misc]
        if current is not None and (skill, arm) == (current[0], current[2]):
            continue
        if current is not None and current[0]:
            phases.append(Phase(current[0], current[1], stamp_ns, current[2]))
        current = (skill, stamp_ns, arm)
    if current is not None and current[0] and end_ns > current[1]:
        phases.append(Phase(current[0], current[1], end_ns, current[2]))
    return phases


def score_demonstration(
    times_ns: np.ndarray, segments: list[dict], phases: list[Phase], expected_frames: dict[str, str]
) -> list[PhaseScore]:
    """Score every phase of one demonstration.

    times_ns (T,): the demonstration's sample times; segments: dicts with start, end
    (sample indices, end exclusive), label and frame; expected_frames: skill -> frame name.
    """
    times = np.asarray(times_ns, dtype=np.int64)
    owner = np.full(times.shape[0], -1)
    for k, seg in enumerate(segments):
        owner[int(seg["start"]) : int(seg["end"])] = k
    scores = []
    for phase in phases:
        inside = (times >= phase.start_ns) & (times < phase.end_ns) & (owner >= 0)
        expected = expected_frames.get(phase.skill)
        if not np.any(inside):
            scores.append(PhaseScore(phase.skill, expected, None, None, 0.0, False))
            continue
        counts = np.bincount(owner[inside], minlength=len(segments))
        best = int(np.argmax(counts))
        seg = segments[best]
        coverage = float(counts[best] / inside.sum())
        scores.append(
            PhaseScore(phase.skill, expected, int(seg["label"]), seg.get("frame"), coverage, seg.get("frame") == expected)
        )
    return scores


def consistency(per_demo: list[list[PhaseScore]]) -> list[bool]:
    """For the n-th phase of every demonstration (as many as the shortest has): one label?"""
    if not per_demo:
        return []
    n = min(len(p) for p in per_demo)
    return [len({p[i].label for p in per_demo}) == 1 and per_demo[0][i].label is not None for i in range(n)]


def score_segmentation(segmentation: list[dict], phases: dict[str, list[Phase]], times_ns: dict[str, np.ndarray],
                       expected_frames: dict[str, str]) -> dict:
    """The paper's named skills against a segmentation: per demonstration and in total.

    segmentation: dicts with demo_id and segments (start, end, label, frame); phases and
    times_ns (the demonstration's sample times) by demo_id. Demonstrations without phases or
    times are skipped. Returns phases (count), recognised (count), consistent_labels (per
    phase position) and demos (per-phase rows).
    """
    per_demo, rows = [], []
    for d in segmentation:
        if d["demo_id"] not in times_ns or d["demo_id"] not in phases:
            continue
        arm = d.get("arm")
        own = [p for p in phases[d["demo_id"]] if arm is None or p.arm is None or p.arm == arm]
        if not own:
            continue
        scores = score_demonstration(np.asarray(times_ns[d["demo_id"]]), d["segments"], own, expected_frames)
        per_demo.append(scores)
        rows.append({
            "demo_id": d["demo_id"],
            **({"arm": arm} if arm is not None else {}),
            "phases": [{"skill": p.skill, "label": p.label, "frame": p.frame, "expected_frame": p.expected_frame,
                        "coverage": round(p.coverage, 3), "recognised": p.recognised} for p in scores],
        })
    return {
        "phases": sum(len(p) for p in per_demo),
        "recognised": sum(s.recognised for p in per_demo for s in p),
        "consistent_labels": consistency(per_demo),
        "demos": rows,
    }


def phases_to_json(phases: dict[str, list[Phase]]) -> dict[str, list[dict]]:
    """{demo_id: [{skill, start_ns, end_ns[, arm]}, ...]} (an experiment's result.json "phases")."""
    return {demo: [{"skill": p.skill, "start_ns": int(p.start_ns), "end_ns": int(p.end_ns),
                    **({"arm": p.arm} if p.arm is not None else {})} for p in ps]
            for demo, ps in phases.items()}


def phases_from_json(doc: dict) -> dict[str, list[Phase]]:
    """Inverse of :func:`phases_to_json`; ValueError on a malformed document."""
    if not isinstance(doc, dict):
        raise ValueError("phases must be an object of demo_id -> list of phases")
    try:
        out = {str(demo): [Phase(str(p["skill"]), int(p["start_ns"]), int(p["end_ns"]),
                                 None if p.get("arm") is None else str(p["arm"])) for p in ps]
               for demo, ps in doc.items()}
    except (KeyError, TypeError, ValueError, OverflowError) as exc:  # OverflowError: int() of an infinity
        raise ValueError(f"malformed phase: {exc!r}") from None
    for demo, ps in out.items():
        if any(p.end_ns <= p.start_ns for p in ps):
            raise ValueError(f"{demo}: a phase ends before it starts")
    return out
