"""The paper's experiment 3, short: the real stack learns the whiteboard survey from four of the
paper's seven demonstrations (all three configurations) and draws the X in one novel configuration,
judged by the simulator (the X inside the "robot" box, nothing in the other two)."""

import json

import pytest

from tests.experiment.cli_runs import experiment_result, run_experiment


@pytest.mark.slow
def test_whiteboard_survey_is_learned_and_replayed_in_a_novel_configuration(tmp_path):
    out = run_experiment("whiteboard", ["--demos", "4", "--trials", "1", "--chains", "4", "--iters", "300", "--seed", "0", "--no-figure"],
                         tmp_path, timeout_s=1200)
    result = experiment_result(out, tmp_path)
    assert [d["config"] for d in result["demonstrations"]] == ["demo-1", "demo-2", "demo-3", "demo-1"]
    assert all(d["success"] for d in result["demonstrations"]), "the teacher demonstrates successfully"
    frames = {s["frame"] for d in result["segmentation"] for s in d["segments"]}
    assert {"holder", "checkbox_robot", "torso"} <= frames, "skills are grounded in the marker box, the robot box and the torso"
    drawn = [p for d in result["paper_skills"]["demos"] for p in d["phases"] if p["skill"] == "draw X"]
    assert drawn and all(p["frame"] == "checkbox_robot" for p in drawn), "the X is drawn in the robot box's frame"
    assert result["trials"] == 1 and result["successes"] == 1, json.dumps(result["trial_results"], indent=1)
    assert out.returncode == 0
