"""The paper's experiment 1, short: the real stack learns pick-and-place from the teacher's 5
demonstrations and performs it in two novel configurations (judged by the simulator)."""

import json
from pathlib import Path

import numpy as np
import pytest

from schemas import messages as m
from schemas import topics as T
from tests.experiment.cli_runs import experiment_result, run_experiment

DEMOS, TRIALS = 5, 2


@pytest.mark.slow
def test_pick_place_is_learned_and_replayed_in_novel_configurations(tmp_path):
    # The experiment's own sampler settings (the paper's 10 chains x 1000 sweeps): with 2 x 150
    # a chain can leave a whole demonstration as one skill, which Algorithm 1 may then replay.
    out = run_experiment("pick-place", ["--demos", str(DEMOS), "--trials", str(TRIALS), "--seed", "0"], tmp_path, timeout_s=1500)
    result = experiment_result(out, tmp_path)
    assert all(d["success"] for d in result["demonstrations"]), "the teacher demonstrates successfully"
    assert result["trials"] == TRIALS
    assert result["successes"] == TRIALS, json.dumps(result["trial_results"], indent=1)
    frames = {s["frame"] for d in result["segmentation"] for s in d["segments"]}
    assert {"red_block", "green_block", "torso"} <= frames, "skills are grounded in both blocks and the torso"
    assert out.returncode == 0
    check_result_document(result, tmp_path)
    check_figure(result, tmp_path)
    check_recording(result, tmp_path)


def check_result_document(result: dict, out_dir: Path) -> None:
    """The result's fields: what was run, one row per demonstration and trial, the segmentation."""
    assert (result["task"], result["seed"]) == ("pick-place", 0)
    assert result["session"].startswith("pick-place-seed0-")
    assert [d["config"] for d in result["demonstrations"]] == [f"demo-{i}" for i in range(1, DEMOS + 1)]
    assert all(d["duration_s"] > 1.0 for d in result["demonstrations"]), result["demonstrations"]
    assert len(result["trial_results"]) == TRIALS
    assert len({t["config"] for t in result["trial_results"]}) == TRIALS, "the trials are different configurations"
    assert all(t["config"].startswith("seed-") and t["detail"].startswith("done") for t in result["trial_results"]), result["trial_results"]
    # one segmentation row per demonstration, each covering it without gaps, every segment framed
    seg = result["segmentation"]
    assert len(seg) == DEMOS and len({d["demo_id"] for d in seg}) == DEMOS
    for d in seg:
        segments = d["segments"]
        assert segments and segments[0]["start"] == 0
        assert all(a["end"] == b["start"] for a, b in zip(segments, segments[1:])), d
        assert all(s["end"] > s["start"] for s in segments)
    assert result["all_segments_framed"] is (all(s["frame"] is not None for d in seg for s in d["segments"]))
    assert np.isfinite(result["segmentation_log_probability"])
    # the teacher's phases, one list per demonstration, scored against the segmentation
    assert set(result["phases"]) == {d["demo_id"] for d in seg}
    for phases in result["phases"].values():
        assert phases and all(p["end_ns"] > p["start_ns"] for p in phases)
        assert all(a["end_ns"] <= b["start_ns"] for a, b in zip(phases, phases[1:]))
    skills = result["paper_skills"]
    assert skills["phases"] == sum(len(p) for p in result["phases"].values())
    assert 0 <= skills["recognised"] <= skills["phases"]
    assert Path(result["mcap"]) == (out_dir / f"{result['session']}.mcap").resolve()
    assert Path(result["figure"]) == (out_dir / "segmentation.png").resolve()


def check_figure(result: dict, out_dir: Path) -> None:
    """The figure is the segmentation drawn: its size follows from the rows and the longest
    demonstration, and every segment's bar is coloured (not the white background)."""
    import cv2

    img = cv2.imread(str(out_dir / "segmentation.png"))
    assert img is not None, "segmentation.png is not a readable image"
    rows = [d for d in result["segmentation"] if d["segments"]]
    length = max(d["segments"][-1]["end"] for d in rows)
    scale, left, row_h, top = 4, 260, 34, 40  # tools/experiment_cmd.py _plot's layout
    assert img.shape == (top + row_h * len(rows) + 20, left + length * scale + 20, 3)
    for r, d in enumerate(rows):
        y = top + r * row_h + 8  # inside the bar, above its label text
        for s in d["segments"]:
            x = left + (s["start"] + s["end"]) * scale // 2
            assert tuple(img[y, x]) != (255, 255, 255), f"{d['demo_id']} segment {s} is not drawn"
    labels = {s["label"] for d in rows for s in d["segments"]}
    bar_colours = {tuple(img[top + r * row_h + 8, left + s["start"] * scale + 1]) for r, d in enumerate(rows) for s in d["segments"]}
    assert len(bar_colours) == len(labels), "one colour per skill label"
    assert (img < 250).any(axis=2).mean() > 0.2, "the figure is mostly blank"


def check_recording(result: dict, out_dir: Path) -> None:
    """The session's MCAP (read with the project's reader) is finished and holds the
    demonstrations and the segmentation the result reports, and the trials' replay events."""
    from services.recording import read_recording

    files = sorted(out_dir.glob(f"{result['session']}*.mcap"))
    assert out_dir / f"{result['session']}.mcap" in files
    rec = read_recording(files)
    assert all(r.finished and r.intact for r in rec.reports), [r.status_line() for r in rec.reports]
    by_topic: dict[str, list] = {}
    for msg in rec.messages:
        by_topic.setdefault(msg.topic, []).append(msg)
    for topic in (T.CLOCK, T.ROBOT_STATE, T.HEAD_IMAGE, T.OBJECT_POSES, T.GROUND_TRUTH, T.JOINT_COMMAND, T.SKILL_REQUEST, T.DMP_PLAN):
        assert by_topic.get(topic.key), f"nothing recorded on {topic.key}"
    demos = [m.Demonstration.model_validate_json(msg.data) for msg in by_topic.get(T.DEMONSTRATION.key, [])]
    seg_ids = [d["demo_id"] for d in result["segmentation"]]
    assert sorted(d.demo_id for d in demos) == sorted(seg_ids), "one recorded Demonstration per segmented one"
    assert all(len(d.times_ns) > 10 and len(d.left) == len(d.times_ns) for d in demos)
    events = [m.TeleopEvent.model_validate_json(msg.data) for msg in by_topic[T.TELEOP_EVENT.key]]
    kinds = [e.kind for e in events]
    assert kinds.count("demo_start") == DEMOS and kinds.count("demo_end") == DEMOS
    assert kinds.count("replay_task") == TRIALS
    segmentations = [m.Segmentation.model_validate_json(msg.data) for msg in by_topic[T.SEGMENTATION.key]]
    assert len(segmentations) == 1
    recorded = [
        {"demo_id": d.demo_id, "arm": d.arm,
         "segments": [{"start": s.start, "end": s.end, "label": s.label, "skill": s.skill, "frame": s.frame} for s in d.segments]}
        for d in segmentations[0].demos
    ]
    assert recorded == result["segmentation"], "the result reports the recorded segmentation"
    assert segmentations[0].log_probability == result["segmentation_log_probability"]
