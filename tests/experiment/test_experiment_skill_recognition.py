"""Scoring a segmentation against the teacher's named skills (pure logic)."""

from __future__ import annotations

import numpy as np

from tools.skill_recognition import consistency, phases_from_steps, score_demonstration

FRAMES = {"reach": "red", "grasp": "red", "home": "torso"}


def _times(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.int64) * 100_000_000  # 10 Hz


def test_phases_merge_consecutive_steps_of_one_skill() -> None:
    steps = [(0, "reach"), (10, "grasp"), (20, "grasp"), (30, "home"), (40, "")]
    phases = phases_from_steps(steps, end_ns=50)
    assert [(p.skill, p.start_ns, p.end_ns) for p in phases] == [("reach", 0, 10), ("grasp", 10, 30), ("home", 30, 40)]


def test_recognised_needs_the_expected_frame_of_the_dominant_segment() -> None:
    t = _times(30)
    phases = phases_from_steps([(t[0], "reach"), (t[10], "grasp"), (t[20], "home")], end_ns=int(t[-1]) + 1)
    segments = [
        {"start": 0, "end": 12, "label": 0, "frame": "red"},
        {"start": 12, "end": 22, "label": 1, "frame": "red"},
        {"start": 22, "end": 30, "label": 2, "frame": "green"},
    ]
    scores = score_demonstration(t, segments, phases, FRAMES)
    assert [s.recognised for s in scores] == [True, True, False]
    assert scores[0].coverage == 1.0 and scores[1].coverage == 0.8
    assert scores[2].frame == "green" and scores[2].expected_frame == "torso"


def test_consistency_compares_labels_phase_by_phase() -> None:
    t = _times(20)
    phases = phases_from_steps([(t[0], "reach"), (t[10], "home")], end_ns=int(t[-1]) + 1)
    a = score_demonstration(t, [{"start": 0, "end": 10, "label": 0, "frame": "red"}, {"start": 10, "end": 20, "label": 1, "frame": "torso"}], phases, FRAMES)
    b = score_demonstration(t, [{"start": 0, "end": 10, "label": 0, "frame": "red"}, {"start": 10, "end": 20, "label": 2, "frame": "torso"}], phases, FRAMES)
    assert consistency([a, b]) == [True, False]


def test_score_segmentation_totals_and_the_phase_json_round_trip() -> None:
    from tools.skill_recognition import phases_from_json, phases_to_json, score_segmentation

    t = _times(20)
    phases = {"d1": phases_from_steps([(t[0], "reach"), (t[10], "home")], end_ns=int(t[-1]) + 1)}
    back = phases_from_json(json_round_trip(phases_to_json(phases)))
    assert back == phases
    segmentation = [
        {"demo_id": "d1", "segments": [{"start": 0, "end": 10, "label": 0, "frame": "red"}, {"start": 10, "end": 20, "label": 1, "frame": "green"}]},
        {"demo_id": "d2", "segments": []},  # no phases: skipped
    ]
    out = score_segmentation(segmentation, back, {"d1": t, "d2": t}, FRAMES)
    assert (out["phases"], out["recognised"]) == (2, 1)
    assert [p["recognised"] for p in out["demos"][0]["phases"]] == [True, False]
    assert [d["demo_id"] for d in out["demos"]] == ["d1"]


def json_round_trip(doc):
    import json

    return json.loads(json.dumps(doc))


def test_phases_keep_their_arm_and_are_scored_on_that_arm_only() -> None:
    from tools.skill_recognition import phases_from_json, phases_to_json, score_segmentation

    t = _times(30)
    steps = [(t[0], "reach", "left"), (t[10], "reach", "right"), (t[20], "home", "right")]
    phases = phases_from_steps(steps, end_ns=int(t[-1]) + 1)
    assert [(p.skill, p.arm) for p in phases] == [("reach", "left"), ("reach", "right"), ("home", "right")]
    assert phases_from_json(json_round_trip(phases_to_json({"d": phases}))) == {"d": phases}
    segmentation = [
        {"demo_id": "d", "arm": "left", "segments": [{"start": 0, "end": 10, "label": 0, "frame": "red"}]},
        {"demo_id": "d", "arm": "right", "segments": [{"start": 10, "end": 20, "label": 0, "frame": "red"},
                                                      {"start": 20, "end": 30, "label": 1, "frame": "torso"}]},
    ]
    out = score_segmentation(segmentation, {"d": phases}, {"d": t}, FRAMES)
    assert (out["phases"], out["recognised"]) == (3, 3), "each arm's phases against that arm's segments"
    assert [(row["arm"], len(row["phases"])) for row in out["demos"]] == [("left", 1), ("right", 2)]
