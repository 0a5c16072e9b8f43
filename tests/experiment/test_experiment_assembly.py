"""`lfd experiment assembly`'s body on a stand-in harness and stand-in watched replays (no stack):
the corrections collected, integration, the trials of every method with their families,
paths and failure reasons, and every automaton written (fsa-ic's with the correction)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from sim.teachers.assembly_assistant import AssemblyAssistant, Assist
from sim.teachers.assembly_corrections import Verdict
from tests.planner.fsa_scenes import segmentation
from tests.planner.test_planner_fsa_corrections import scene
from tools.experiments import assembly
from tools.experiments import watched_replay as wr


class StubHarness:
    def __init__(self) -> None:
        self.rows = scene()
        self.segmented: list = []
        self.configs: list[str] = []

    def demonstrate(self, task, names, *, teacher_seed, result):
        result["demonstrations"] = [{"config": n} for n in names]
        return {}

    def segment(self, *, demo_ids=None, **_kw):
        self.segmented.append(demo_ids)
        rows = self.rows if demo_ids is not None else {k: v for k, v in self.rows.items() if k != "c1"}
        return segmentation(rows)

    def assembled_demonstrations(self):
        return {d.demo_id: d for d, _b, _l in self.rows.values()}

    def reset_and_settle(self, task, config, settle_s):
        self.configs.append(config)
        return 0


def _outcome(config, method, correct):
    family = config.params["family"]
    if correct:
        return wr.WatchedOutcome(success=True, detail="corrected", corrected=True, correction_id="c1", path=["left-0"],
                                 verdict=Verdict("missed grasp", 1, "closed on nothing"))  # fmt: skip
    if method == "asm":  # every primitive at every step: it picks left-1 again and again
        pick = {"node": "left-1", "rule": "nearest-neighbour", "chosen": "left-1", "candidates": {"left-0": 0.31, "left-1": 0.12, "left-2": 0.4}}
        return wr.WatchedOutcome(success=False, detail="failed: no progress: node left-1 chosen 4 times", path=["left-1"] * 4,
                                 decisions=[pick] * 4)  # fmt: skip
    if method == "fsa-basic":  # one node for two primitives: its classifier sends it to the end
        return wr.WatchedOutcome(success=False, detail="done: end node reached", path=["left-0", "end"], decisions=[
            {"node": "start", "rule": "single-successor", "chosen": "left-0", "candidates": {"left-0": None}},
            {"node": "left-0", "rule": "nearest-neighbour", "chosen": "end", "candidates": {"left-0": 0.2, "end": 0.05}}])  # fmt: skip
    if method == "fsa-split" and family == "far":
        return wr.WatchedOutcome(success=False, detail="failed: x", verdict=Verdict("stopped short", 1, "short"), path=["left-0"])
    if method == "fsa-split" and family == "difficult-angle":  # the assistant slid the leg under the fingers
        return wr.WatchedOutcome(success=True, detail="done: end node reached", held=True, path=["left-0", "left-1", "end"],
                                 assists=[Assist("leg", (0.0, 0.02, 0.0), 5, "the fingers closed 2.0 cm off the leg's axis")])
    return wr.WatchedOutcome(success=True, detail="done: end node reached", held=True, path=["left-0", "left-1", "end"])


def test_body_collects_corrections_integrates_and_runs_every_method(tmp_path: Path, monkeypatch) -> None:
    calls = []

    def fake(h, config, *, decisions, method, correct, timeout_s, settle_s=1.0, teacher_seed=0, assistant=None):
        calls.append((config.name, method, correct))
        assert (assistant is None) == correct, "the assistant helps in the trials, not while a correction is demonstrated"
        assert assistant is None or isinstance(assistant, AssemblyAssistant)
        return _outcome(config, method, correct)

    monkeypatch.setattr(wr, "watched_replay", fake)
    monkeypatch.setattr(wr, "decision_inbox", lambda h: None)
    h = StubHarness()
    args = argparse.Namespace(demos=8, chains=1, iters=1, seed=3, out_dir=tmp_path, methods=list(assembly.METHODS), trials=10,
                              corrections_in=["far-1", "difficult-angle-1"], perception_settle=1.0, trial_timeout=100.0, wrist_roll_speed=3.0,
                              phase_convergence=0.999, grasp_split=0.05, held_aim=True)  # fmt: skip
    result: dict = {}
    assembly.body(h, args, result)

    assert calls[:2] == [("far-1", "fsa-split", True), ("difficult-angle-1", "fsa-split", True)]
    assert [c["config"] for c in result["corrections"]] == ["far-1", "difficult-angle-1"]
    assert result["corrections"][0]["correction_node"] == "left-2" and result["corrections_integrated"] == ["c1", "c1"]
    assert h.segmented[0] is None and set(h.segmented[1]) == {"d1", "d2", "c1"}, "integration segments everything anew"
    assert isinstance(result["integration_s"], float)
    trials = result["trial_configs"]
    assert len(trials) == 10 and len(set(trials)) == 10
    methods = result["methods"]
    assert list(methods) == ["asm", "fsa-basic", "fsa-split", "fsa-ic"]
    for method, rows in methods.items():
        assert [r["config"] for r in rows["trial_results"]] == trials, "every method faces the same configurations"
        assert [r["family"] for r in rows["trial_results"]] == list(assembly.FAMILY_PATTERN)
        assert all(set(r) >= {"config", "family", "success", "assists", "path", "method"} for r in rows["trial_results"])
    assert methods["asm"]["successes"] == 0 and {r["reason"] for r in methods["asm"]["trial_results"]} == {"a loop"}
    assert {r["reason"] for r in methods["fsa-basic"]["trial_results"]} == {"misclassification"}
    split = methods["fsa-split"]
    assert split["successes"] == 7 and {r["reason"] for r in split["trial_results"] if not r["success"]} == {"out of reach"}
    # reported both ways: the 3 difficult-angle successes needed an assist each, so strict 4 of 10
    assert split["strict_successes"] == 4 and split["assists_per_success"] == round(3 / 7, 2)
    helped = [r for r in split["trial_results"] if r["assists"]]
    assert [r["family"] for r in helped] == ["difficult-angle"] * 3 and not any(r["strict_success"] for r in helped)
    assert helped[0]["assisted"] == [{"object": "leg", "offset_m": [0.0, 0.02, 0.0], "why": "the fingers closed 2.0 cm off the leg's axis"}]
    assert methods["fsa-ic"]["strict_successes"] == 10 and methods["fsa-ic"]["assists_per_success"] == 0.0
    assert methods["fsa-ic"]["successes"] == 10 and len(result["trial_results"]) == 40
    ic = result["fsa"]["fsa-ic"]
    assert ic["corrections"] and ic["corrections"][0].startswith("c1: the person took over")
    assert result["fsa"]["fsa-split"]["corrections"] == []
    for method in assembly.METHODS:
        assert (tmp_path / method / "fsa.json").exists()
    # the reasons, shown from the recorded decisions
    assert methods["asm"]["trial_results"][0]["evidence"].startswith("left-1 chosen 4 times in 4 decisions; at left-1 (nearest-neighbour) chose left-1 (0.120)")
    assert methods["fsa-basic"]["trial_results"][0]["evidence"] == "at left-0 (nearest-neighbour) chose end (0.050) over left-0 0.200"
    from tools.session_report import report_markdown

    report = report_markdown(result, tmp_path)
    assert "| fsa-split | 7 / 10 | 4 / 10 | 0.43 | out of reach x3 |" in report
    assert "### Why `asm` failed" in report and "`left-1 x4`" in report and "### Why `fsa-ic` failed" not in report


def test_trial_configurations_have_the_papers_families_and_depend_on_the_seed() -> None:
    from sim.tasks import make_task

    task = make_task("assembly")
    names = assembly.trial_configurations(0, 10)
    assert [task.configuration(n).params["family"] for n in names] == list(assembly.FAMILY_PATTERN)
    assert names == assembly.trial_configurations(0, 10) and names != assembly.trial_configurations(1, 10)


@pytest.mark.parametrize(
    ("outcome", "reason"),
    [
        (wr.WatchedOutcome(success=False, detail="failed: step limit: 40 skills run"), "a loop"),
        (wr.WatchedOutcome(success=False, detail="done: x", verdict=Verdict("missed grasp", 0, "")), "a missed grasp"),
        (wr.WatchedOutcome(success=False, detail="failed: x", verdict=Verdict("stopped short", 0, "")), "out of reach"),
        (wr.WatchedOutcome(success=False, detail="done: x", held=True), "a failed insertion"),
        (wr.WatchedOutcome(success=False, detail="timed out after 150 s", held=True), "timed out"),
        (wr.WatchedOutcome(success=False, detail="failed: skill left/1@leg (r) refused: goal unreachable: 72 mm off"), "out of reach"),
        (wr.WatchedOutcome(success=False, detail="failed: skill right/2@top (r) refused: joint 6 would jump", held=True),
         "failed: skill right/2@top (r) refused: joint 6 would jump"),
        (wr.WatchedOutcome(success=False, detail="done: x"), "misclassification"),
        # the watcher calls an end reached before the leg was ever held "gave up"; the automaton chose the end
        (wr.WatchedOutcome(success=False, detail="done: end node reached after 10 skills (left-0 -> end)",
                           verdict=Verdict("gave up", 0, "")), "misclassification"),
        (wr.WatchedOutcome(success=False, detail="failed: no decision at node left-1: ...", verdict=Verdict("gave up", 0, "")),
         "failed: no decision at node left-1: ..."),
        (wr.WatchedOutcome(success=False, detail="failed: no decision at node left-1: ..."), "failed: no decision at node left-1: ..."),
        # the end reached with refused exemplars replaced on the way (seed 1's far fsa-basic trial): the automaton chose the end
        (wr.WatchedOutcome(success=False, detail="done: end node reached after 15 skills (left-0 -> end); 8 refused and replaced"),
         "misclassification"),
        (wr.WatchedOutcome(success=False, detail="done: end node reached after 14 skills (left-0 -> end); 1 refused and replaced",
                           held=True), "a failed insertion"),
    ],
)
def test_failure_reasons(outcome, reason) -> None:
    assert assembly.failure_reason(outcome) == reason


def test_the_wrist_roll_speed_phase_convergence_and_grasp_split_reach_the_services_through_their_environment() -> None:
    parser = argparse.ArgumentParser()
    assembly.register(parser)
    assert assembly.service_env(parser.parse_args([])) == {"LFD_EXECUTOR_WRIST_ROLL_SPEED_RAD_S": "3",
                                                          "LFD_EXECUTOR_PHASE_CONVERGENCE": "0.999",
                                                          "LFD_SEGMENTER_GRASP_SPLIT_M": "0.05", "LFD_PLANNER_HELD_AIM": "1"}
    env = assembly.service_env(parser.parse_args(["--wrist-roll-speed", "1", "--phase-convergence", "0.95", "--grasp-split", "0",
                                                  "--no-held-aim"]))  # fmt: skip
    assert env == {"LFD_EXECUTOR_WRIST_ROLL_SPEED_RAD_S": "1", "LFD_EXECUTOR_PHASE_CONVERGENCE": "0.95",
                   "LFD_SEGMENTER_GRASP_SPLIT_M": "0", "LFD_PLANNER_HELD_AIM": "0"}
