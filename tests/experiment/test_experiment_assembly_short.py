"""The assembly experiment, short, on the real stack: two two-arm demonstrations, a quick
segmentation, one correction (fsa-split replayed with the far leg, the correction teacher
watching), integration, and one trial per method; the result's layout and the correction
in fsa-ic's automaton."""

import numpy as np
import pytest

from schemas.messages import MAX_ASSIST_M
from tests.experiment.cli_runs import experiment_result, run_experiment
from tools.experiments.assembly import METHODS


@pytest.mark.slow
def test_a_short_assembly_run_collects_a_correction_integrates_it_and_runs_one_trial_per_method(tmp_path):
    out = run_experiment("assembly", ["--demos", "2", "--trials", "1", "--chains", "2", "--iters", "150", "--corrections-in", "far-1",
                                      "--seed", "0"], tmp_path, timeout_s=2400)  # fmt: skip
    result = experiment_result(out, tmp_path)
    assert [d["config"] for d in result["demonstrations"]] == ["demo-1", "demo-2"]
    assert all(d["success"] for d in result["demonstrations"]), result["demonstrations"]

    (correction,) = result["corrections"]
    assert correction["config"] == "far-1"
    assert correction["corrected"], f"fsa-split with the far leg should have needed the teacher: {correction}"
    assert correction["correction_node"], "the correction names the node that was running at the stop"
    assert result["corrections_integrated"] == [correction["demo_id"]]
    assert isinstance(result["integration_s"], float) and result["integration_s"] > 0
    demo_ids = {d["demo_id"] for d in result["demonstrations"]}
    integrated = {d["demo_id"] for d in result["integration_segmentation"]}
    assert integrated == demo_ids | {correction["demo_id"]}, "integration segments the demonstrations and the correction anew"

    assert list(result["methods"]) == list(METHODS)
    (config,) = result["trial_configs"]
    for method in METHODS:
        rows = result["methods"][method]
        (trial,) = rows["trial_results"]
        assert trial["config"] == config and trial["family"] == "straight" and trial["method"] == method
        assert {"success", "strict_success", "assists", "assisted", "path"} <= set(trial)
        assert trial["assists"] == len(trial["assisted"])
        assert all(float(np.linalg.norm(a["offset_m"])) <= MAX_ASSIST_M + 1e-4 for a in trial["assisted"]), trial["assisted"]
        assert trial["success"] or (trial["reason"] and trial["evidence"]), trial
        assert rows["successes"] == int(trial["success"]) and rows["strict_successes"] == int(trial["strict_success"])
        assert (tmp_path / method / "fsa.json").exists()
    ic = result["fsa"]["fsa-ic"]
    assert "error" not in ic, ic
    assert ic["corrections"] and ic["corrections"][0].startswith(f"{correction['demo_id']}: the person took over"), ic
    assert result["fsa"]["fsa-split"]["corrections"] == []
