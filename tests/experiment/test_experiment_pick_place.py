"""The paper's experiment 1, short: the real stack learns pick-and-place from the teacher's 5
demonstrations and performs it in two novel configurations (judged by the simulator)."""

import json
import subprocess
import sys

import pytest

from tools.launcher import REPO_ROOT


@pytest.mark.slow
def test_pick_place_is_learned_and_replayed_in_novel_configurations(tmp_path):
    out = subprocess.run(
        # The experiment's own sampler settings (the paper's 10 chains x 1000 sweeps): with 2 x 150
        # a chain can leave a whole demonstration as one skill, which Algorithm 1 may then replay.
        [sys.executable, "-m", "tools.cli", "experiment", "pick-place", "--demos", "5", "--trials", "2",
         "--seed", "0", "--out", str(tmp_path)],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=1500,
    )
    result = json.loads((tmp_path / "result.json").read_text())
    assert "error" not in result, out.stderr[-3000:]
    assert all(d["success"] for d in result["demonstrations"]), "the teacher demonstrates successfully"
    assert result["trials"] == 2
    assert result["successes"] == 2, json.dumps(result["trial_results"], indent=1)
    frames = {s["frame"] for d in result["segmentation"] for s in d["segments"]}
    assert {"red_block", "green_block", "torso"} <= frames, "skills are grounded in both blocks and the torso"
    assert (tmp_path / "segmentation.png").stat().st_size > 0
    assert out.returncode == 0
