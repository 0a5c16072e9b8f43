"""The peg-in-hole experimenter (tools/experiments/peg_in_hole.py) on constructed ground truth:
the camera error goes on when the peg is lifted and off when it first comes down near the hole,
attempts are counted with their outcome, and a failed trial is told apart by what was seen."""

import json

import numpy as np
import pytest

from sim.tasks import make_task
from sim.tasks.peg_in_hole import HOLE_DEPTH_M, PEG_HALF_M
from tools.experiments.peg_in_hole import MISS_ERROR_M, InsertionWatch, miss_error

CONFIG = make_task("peg-in-hole").configuration("demo-1")
HOLE = CONFIG.pose("hole")
ERROR = (0.02, 0.0, 0.0)


def peg_at(dx: float, dy: float, bottom_m: float) -> np.ndarray:
    """torso_from_peg with its centre (dx, dy) from the hole's and its bottom bottom_m above the table top."""
    pose = np.array(HOLE)
    pose[:3, 3] = HOLE[:3, 3] + [dx, dy, bottom_m + PEG_HALF_M[2]]
    return pose


def feed(watch: InsertionWatch, poses: list[np.ndarray]) -> list:
    return [(k, sent) for k, p in enumerate(poses) if (sent := watch.observe(k * 200_000_000, p)) is not None]


def _lift_and_carry(start: np.ndarray) -> list[np.ndarray]:
    up = np.array(start)
    up[2, 3] += 0.10
    return [start, start, up, peg_at(0.0, 0.0, 0.05)]


def test_a_miss_then_an_insertion_two_attempts_and_the_error_only_on_the_first():
    start = peg_at(-0.05, 0.25, 0.0)  # standing on the table away from the hole
    watch = InsertionWatch(CONFIG, ERROR)
    poses = _lift_and_carry(start) + [
        peg_at(0.02, 0.0, 0.0), peg_at(0.02, 0.0, -0.001),  # lands beside the hole: attempt 1
        peg_at(0.02, 0.0, 0.03), peg_at(0.0, 0.0, 0.03),  # lifted, re-aimed
        peg_at(0.0, 0.0, -0.01), peg_at(0.0, 0.0, -(HOLE_DEPTH_M - 0.006)),  # in: attempt 2
    ]
    assert feed(watch, poses) == [(2, ERROR), (4, (0.0, 0.0, 0.0))], "on when lifted, off at the first touch-down"
    assert [a.inserted for a in watch.attempts] == [False, True]
    assert json.loads(json.dumps([a.to_json() for a in watch.attempts]))[1]["inserted"] is True, "plain JSON"
    assert watch.attempts[0].centre_off_m == pytest.approx(0.02)
    assert watch.attempts[1].deepest_m == pytest.approx(HOLE_DEPTH_M - 0.006)


def test_a_peg_that_falls_over_beside_the_hole_is_not_in():
    """A peg lying on its side has its centre low, 'bottom' 3 cm below the table top by the
    upright formula: it is not an insertion, nor is an upright peg that sank beside the hole."""
    start = peg_at(-0.05, 0.25, 0.0)
    watch = InsertionWatch(CONFIG, ERROR)
    lying = peg_at(0.05, 0.02, -0.03)
    lying[:3, :3] = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # its axis horizontal
    feed(watch, _lift_and_carry(start) + [peg_at(0.005, 0.006, 0.001), lying, lying, peg_at(0.04, 0.0, -0.04)])
    assert len(watch.attempts) == 1 and not watch.attempts[0].inserted
    assert watch.failure_reason("done: end").startswith("gave up with the peg out after 1 attempts")


def test_the_wrong_exits_and_a_missed_grasp_are_named():
    start = peg_at(-0.05, 0.25, 0.0)
    retried = InsertionWatch(CONFIG, ERROR)
    feed(retried, _lift_and_carry(start) + [peg_at(0.0, 0.0, -0.04), peg_at(0.0, 0.0, 0.03), peg_at(0.02, 0.0, 0.0)])
    assert [a.inserted for a in retried.attempts] == [True, False]
    assert retried.failure_reason("done: end").startswith("retried after an insertion (attempt 1 of 2")
    gave_up = InsertionWatch(CONFIG, ERROR)
    feed(gave_up, _lift_and_carry(start) + [peg_at(0.02, 0.0, 0.0)])
    assert gave_up.failure_reason("done: end node reached").startswith("gave up with the peg out after 1 attempts")
    never = InsertionWatch(CONFIG, ERROR)
    assert feed(never, [start] * 5) == [] and never.attempts == []
    assert never.failure_reason("failed: x").startswith("the peg was never lifted")


def test_the_camera_error_is_horizontal_in_range_and_drawn_from_the_seed():
    errors = [miss_error(0, k) for k in range(50)]
    sizes = [np.hypot(e[0], e[1]) for e in errors]
    assert all(MISS_ERROR_M[0] <= s <= MISS_ERROR_M[1] for s in sizes) and all(e[2] == 0.0 for e in errors)
    assert miss_error(0, 3) == errors[3] and miss_error(1, 3) != errors[3]
    assert len({round(np.arctan2(e[1], e[0]), 3) for e in errors}) == 50, "directions vary"


def test_the_report_counts_each_methods_trials_from_the_results_list(tmp_path):
    """Pick-place and peg-in-hole keep one trial list with each trial's method (assembly keeps one per method)."""
    from tools.session_report import report_markdown

    trials = [
        {"config": "seed-1", "method": "fsa-split", "success": True},
        {"config": "seed-1", "method": "sequence", "success": False, "reason": "gave up with the peg out after 1 attempts"},
        {"config": "seed-2", "method": "fsa-split", "success": False, "reason": "the peg was never lifted", "path": ["left-0", "end"]},
        {"config": "seed-2", "method": "sequence", "success": True},
    ]
    result = {"experiment": "peg-in-hole", "seed": 0, "trial_results": trials,
              "methods": {"fsa-split": {"trials": 2, "successes": 1}, "sequence": {"trials": 2, "successes": 1}}}  # fmt: skip
    report = report_markdown(result, tmp_path)
    assert "| fsa-split | 1 / 2 |  |  | the peg was never lifted x1 |" in report
    assert "| sequence | 1 / 2 |  |  | gave up with the peg out after 1 attempts x1 |" in report
    assert "### Why `fsa-split` failed" in report and "`left-0 -> end`" in report


def test_the_error_goes_on_when_the_gripper_closes_on_the_peg_before_it_is_lifted():
    """The move over the hole is planned right after the grasp, from where perception places
    the hole then: the error must be on by the time the gripper has closed, not only once the
    peg is in the air. Closing counts only after the gripper was seen open."""
    watch = InsertionWatch(CONFIG, ERROR)
    assert watch.gripper(0.0) is None, "closed at the start (never seen open): not a grasp"
    assert watch.gripper(0.08) is None and watch.gripper(0.065) is None
    assert watch.gripper(0.059) is None, "a reach that holds the gripper half open is not the grasp"
    assert watch.gripper(0.041) == ERROR and watch.error_on
    assert watch.gripper(0.04) is None, "sent once"
    start = peg_at(-0.05, 0.25, 0.0)
    assert feed(watch, _lift_and_carry(start) + [peg_at(0.02, 0.0, 0.0)]) == [(4, (0.0, 0.0, 0.0))], "off at the touch-down"
    assert watch.gripper(0.08) is None and watch.gripper(0.04) is None, "never on again in the trial"


def test_the_experiments_settings_reach_the_services_through_their_environment():
    import argparse

    from tools.experiments import peg_in_hole

    parser = argparse.ArgumentParser()
    peg_in_hole.register(parser)
    env = peg_in_hole.service_env(parser.parse_args([]))
    assert env == {"LFD_PLANNER_CLASSIFIER_FRAME": "node", "LFD_EXECUTOR_CONTACT_STOP": "1", "LFD_EXECUTOR_CONTACT_FORCE_N": "",
                   "LFD_SIM_GRIPPER_SQUEEZE_RAD": "", "LFD_SIM_ARM_STIFFNESS_SCALE": "", "LFD_PLANNER_HELD_AIM": "1"}  # fmt: skip
    args = parser.parse_args(["--classifier-frame", "torso", "--no-contact-stop", "--gripper-squeeze-rad", "0.01", "--retry-style", "fluid",
                              "--contact-force", "20", "--arm-stiffness-scale", "0.3", "--no-held-aim"])  # fmt: skip
    env = peg_in_hole.service_env(args)
    assert env == {"LFD_PLANNER_CLASSIFIER_FRAME": "torso", "LFD_EXECUTOR_CONTACT_STOP": "0", "LFD_EXECUTOR_CONTACT_FORCE_N": "20",
                   "LFD_SIM_GRIPPER_SQUEEZE_RAD": "0.01", "LFD_SIM_ARM_STIFFNESS_SCALE": "0.3", "LFD_PLANNER_HELD_AIM": "0"}  # fmt: skip
    assert args.retry_style == "fluid"
