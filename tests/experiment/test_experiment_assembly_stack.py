"""The paper's Table 1 experiment, short, on the real stack: two teacher demonstrations of the
assembly, one contingency replay that the correction teacher corrects through the bus, the
trials of every method in one novel configuration with the scripted assistant at the table,
integration (everything segmented anew) and fsa-ic with the correction in it."""

import json
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from schemas import messages as m
from schemas import topics as T
from tools.experiments.assembly import METHODS
from tools.launcher import REPO_ROOT

DEMOS = 2


def _experiment(out_dir: Path, timeout_s: float) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "tools.cli", "experiment", "assembly", "--demos", str(DEMOS), "--trials", "1",
           "--corrections-in", "difficult-angle-1", "--chains", "2", "--iters", "150", "--seed", "0", "--out", str(out_dir)]  # fmt: skip
    proc = subprocess.Popen(cmd, cwd=REPO_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGTERM)  # it takes its stack down and writes what it did
        try:
            stdout, stderr = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, stderr = proc.communicate()
        raise AssertionError(f"lfd experiment assembly took over {timeout_s:.0f} s; stderr: {stderr[-3000:]}") from None
    return subprocess.CompletedProcess(cmd, proc.returncode, stdout, stderr)


@pytest.mark.slow
def test_a_short_assembly_run_collects_a_correction_and_runs_every_method(tmp_path):
    out = _experiment(tmp_path, timeout_s=1500)
    result = json.loads((tmp_path / "result.json").read_text())
    assert "error" not in result, out.stderr[-3000:]
    assert all(d["success"] for d in result["demonstrations"]), "the teacher demonstrates successfully"

    # the correction: fsa-split's standard grasp misses the leg lying across the fingers, the
    # correction teacher takes over, and the segmenter makes a flagged correction demonstration
    (corr,) = result["corrections"]
    assert corr["config"] == "difficult-angle-1" and corr["corrected"], corr
    assert corr["correction_node"], "the node that was running when the stop came"

    # integration: the demonstrations and the correction segmented anew, fsa-ic built with it
    assert result["corrections_integrated"] == [corr["demo_id"]]
    assert {d["demo_id"] for d in result["integration_segmentation"]} >= {corr["demo_id"]}
    assert result["integration_s"] > 0
    assert result["fsa"]["fsa-ic"]["corrections"], "the correction's branch is in fsa-ic's automaton"
    for method in METHODS:
        assert (tmp_path / method / "fsa.svg").exists()

    # one trial per method, every trial reported both ways with its path and, when it failed, why
    assert list(result["methods"]) == list(METHODS)
    for method, rows in result["methods"].items():
        (trial,) = rows["trial_results"]
        assert trial["config"] == result["trial_configs"][0] and trial["method"] == method
        assert set(trial) >= {"family", "success", "strict_success", "assists", "assisted", "path", "decisions"}
        assert trial["strict_success"] == (trial["success"] and trial["assists"] == 0)
        assert trial["path"] == [d["chosen"] for d in trial["decisions"]]
        assert all(abs(a["offset_m"][0]) ** 2 + a["offset_m"][1] ** 2 + a["offset_m"][2] ** 2 <= m.MAX_ASSIST_M**2 + 1e-9
                   for a in trial["assisted"])  # fmt: skip
        if not trial["success"]:
            assert trial["reason"] and trial["evidence"]
    report = (tmp_path / "report.md").read_text()
    assert "## The methods (the paper's Table 1)" in report

    # the correction on the bus: the recorded demonstration is flagged and starts with the replay
    from services.recording import read_recording

    rec = read_recording(sorted(tmp_path.glob(f"{result['session']}*.mcap")))
    demos = [m.Demonstration.model_validate_json(x.data) for x in rec.messages if x.topic == T.DEMONSTRATION.key]
    (flagged,) = [d for d in demos if d.is_correction]
    assert flagged.demo_id == corr["demo_id"] and flagged.correction_node == corr["correction_node"]
    assert flagged.correction_start_ns > flagged.start_ns, "the replay before the stop is part of the correction"
