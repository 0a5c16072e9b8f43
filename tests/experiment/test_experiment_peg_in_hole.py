"""The peg-in-hole experiment, short, on the real stack: four of the paper's demonstrations
(three of them with missed insertions), a quick segmentation, the automaton, and one trial in a
novel configuration with perception's hole put off for its first insertion; the result's layout."""

import numpy as np
import pytest

from sim.tasks import make_task
from tests.experiment.cli_runs import experiment_result, run_experiment
from tools.experiments.peg_in_hole import MISS_ERROR_M


@pytest.mark.slow
def test_a_short_peg_in_hole_run_records_demonstrations_with_misses_and_a_trial_with_its_attempts(tmp_path):
    out = run_experiment("peg-in-hole", ["--demos", "4", "--trials", "1", "--chains", "2", "--iters", "150", "--seed", "0"],
                         tmp_path, timeout_s=1500)
    result = experiment_result(out, tmp_path)
    task = make_task("peg-in-hole")
    configs = [d["config"] for d in result["demonstrations"]]
    assert configs == ["paper-1", "paper-2", "paper-3", "paper-4"] and all(d["success"] for d in result["demonstrations"])
    misses = {name: int(task.configuration(name).params["missed_insertions"]) for name in configs}
    assert result["missed_insertions"] == misses and sorted(misses.values()) == [0, 1, 2, 3]
    for demo in result["demonstrations"]:
        skills = [p["skill"] for p in result["phases"][demo["demo_id"]]]
        assert ("missed insertion" in skills) == (misses[demo["config"]] > 0), (demo, skills)
    assert (tmp_path / "fsa-split" / "fsa.json").exists()
    assert result["trials"] == 1 and len(result["trial_results"]) == 1
    trial = result["trial_results"][0]
    assert {"config", "method", "success", "attempts", "attempt_outcomes", "miss", "miss_error_m", "path"} <= set(trial)
    assert trial["miss"] == "hole" and result["miss"] == "hole" and result["held_aim"] is True, "the defaults"
    assert MISS_ERROR_M[0] - 1e-4 <= float(np.hypot(*trial["miss_error_m"][:2])) <= MISS_ERROR_M[1] + 1e-4
    assert trial["attempts"] == len(trial["attempt_outcomes"]) and trial["path"][-1:] in (["end"], [])
    if trial["attempts"]:
        assert not trial["attempt_outcomes"][0]["inserted"], "the first insertion, aimed at the hole perception put off, misses"
    assert trial["success"] or trial["reason"]
    assert result["methods"]["fsa-split"]["trials"] == 1
