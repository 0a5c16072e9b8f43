"""`lfd experiment peg-in-hole`: the paper's section 4.3.3 on the real stack, with a first insertion that misses.

The teacher demonstrates the paper's set (``paper-demos``: three insertions at the first try,
eight after one to three misses), the BP-AR-HMM segments the demonstrations, the automaton of
each ``--method`` is built, then the task is replayed in novel configurations drawn from the
seed. In every trial the first insertion is made to miss, and the miss is real in the physics:
once the gripper closes on the peg, perception's pose of the hole is put 1.5-2.5 cm off in a
horizontal direction drawn from the seed (``--miss hole``, the default: the ``object_error``
perception control on the table with the hole, as a misread marker would; the peg in the hand
is seen where it is), so the first insertion is aimed beside the hole and the peg lands on the
table top; the error is cleared the moment the peg first comes down near the hole (the
experimenter watches the ground truth), so a retry is aimed right. ``--miss camera`` puts the
error into the head camera's reported position instead (the ``camera_error`` sim control:
perception places everything it sees that far off, the held peg too, so with ``--held-aim``
the first insertion is aimed at the hole anyway and goes in). Success is the task's predicate
(the peg in the hole, upright, released, still).

    lfd experiment peg-in-hole [--demos 11] [--trials 10] [--seed S] [--method fsa-split[,...]] [--retry-style feel|fluid]
                               [--classifier-frame node|torso] [--miss hole|camera] [--held-aim] [--json OUT]

The transition classifiers see the observation relative to the object each node's segments are
framed in (``--classifier-frame node``: the hole, for the insertion's exit), where "in" and "1 cm
beside" differ by centimetres and the hole's place on the table does not count; ``torso`` is
the paper's frame.

Each trial records ``config``, ``method``, ``success``, ``attempts`` (how often the peg came
down near the hole, from the ground truth) with each attempt's outcome, the node path the
planner took, the miss's error, and the reason of a failure. Exit 0 when every trial succeeded.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field

import numpy as np

from schemas import messages as m
from schemas.conversions import matrix_from_pose
from services.bus.node import Inbox
from sim.tasks.base import TaskConfig
from sim.tasks.peg_in_hole import HOLE_DEPTH_M, MAX_TILT_RAD, PEG_HALF_M, hole_half_extents_m
from sim.teachers.peg_in_hole import RETRY_STYLES
from tools.experiments.harness import (
    ExperimentError,
    Harness,
    add_common_args,
    novel_configurations,
    segment_and_score,
    trial_record,
    write_automata,
)
from tools.experiments.pick_place import methods_arg
from tools.experiments.watched_replay import decision_inbox, decision_path, decision_record, decisions_since

TASK = "peg-in-hole"
DESCRIPTION = "the paper's section 4.3.3: peg-in-hole from 3 clean and 8 retrying demonstrations, the first insertion made to miss"
#: the error of the first insertion (the hole's or the camera's): its size (m) is drawn from this range
MISS_ERROR_M = (0.015, 0.025)
#: where the first insertion's error goes: perception's pose of the hole, or the head camera's reported position
MISSES = ("hole", "camera")
#: the object perception sees the hole by (the table top it is cut in carries the marker)
HOLE_OBJECT = "table"
#: the gripper closed on the peg (the error goes on): its opening falls below
#: GRASPING_M after it was at least OPENED_M (m; the peg is 4 cm wide, the gripper opens to 8; a
#: replayed reach may hold it near 6 cm, and the error must not be on before the grasp's own
#: skill has been planned, or the grasp is aimed beside the peg)
OPENED_M, GRASPING_M = 0.06, 2 * PEG_HALF_M[0] + 0.005
#: or, if the closing was not seen, the peg lifted this far above where it stood (m)
LIFTED_M = 0.01
#: the peg's bottom within this of the table top (or below it) and its centre within
#: NEAR_HOLE_M of the hole's: it came down on the hole, an attempt (m)
DOWN_M = 0.006
NEAR_HOLE_M = 0.06
#: the peg's bottom this far above the table top again: that attempt is over (m; below the
#: 1 cm lift of the fluid teacher's retries, above DOWN_M)
UP_M = 0.008


def register(parser: argparse.ArgumentParser) -> None:
    add_common_args(parser, trials=10)
    parser.add_argument("--demos", type=int, default=11, help="demonstrations of the paper's set (paper-1 .. paper-11)")
    parser.add_argument(
        "--method", type=methods_arg, default=["fsa-split"], metavar="M[,M...]",
        help="sequencing methods, each replaying every trial (fsa-split, fsa-basic, asm, sequence; default fsa-split)",
    )  # fmt: skip
    parser.add_argument(
        "--retry-style", choices=RETRY_STYLES, default=RETRY_STYLES[0],
        help="the teacher's retries: 'feel' (default: a hold at the hover before each descent and at the bottom) or 'fluid' "
             "(the paper's: no holds, a 1 cm lift while re-aiming)",
    )  # fmt: skip
    parser.add_argument(
        "--contact-stop", action=argparse.BooleanOptionalAction, default=True,
        help="the executor's guarded moves (default on): an attempt that lands on the table top stops pressing there, as the "
             "teacher does, instead of driving the held peg into the table (it slides and tilts in the fingers)",
    )  # fmt: skip
    parser.add_argument(
        "--contact-force", type=float, default=None, metavar="N",
        help="the guarded moves also stop a press this hard (N) that the tool does not give to (the robot state's joint "
             "efforts through the Jacobian), at the touch instead of once the peg has slid in the fingers (default off)",
    )  # fmt: skip
    parser.add_argument(
        "--gripper-squeeze-rad", type=float, default=None,
        help="the simulator's grip force (how far past the measured finger angle a closing gripper is driven; default the "
             "simulator's 0.003 rad, about 20 N per pad)",
    )  # fmt: skip
    parser.add_argument(
        "--arm-stiffness-scale", type=float, default=None,
        help="the simulator's arm joint stiffness times this (damping times its square root; default 1): a softer arm pushes "
             "a blocked peg less hard, so the guarded move stops it before it slides in the fingers",
    )  # fmt: skip
    parser.add_argument(
        "--held-aim", action=argparse.BooleanOptionalAction, default=True,
        help="the planner moves the tool so the peg, as perception sees it in the hand, follows the demonstration (default on; "
             "off: the tool follows it; docs/algorithms.md 8.12): a peg that slid or tilted in the fingers at a miss is aimed anew",
    )  # fmt: skip
    parser.add_argument(
        "--miss", choices=MISSES, default=MISSES[0],
        help="the first insertion's error: 'hole' (default: perception's pose of the hole is off, the held peg is seen right) or "
             "'camera' (the head camera's reported position is off, so everything perception sees is, the held peg too)",
    )  # fmt: skip
    parser.add_argument(
        "--classifier-frame", choices=("node", "torso"), default="node",
        help="the frame the transition classifiers see the observation in: 'node' (default: relative to the object the node's "
             "segments are framed in, the hole for the insertion) or 'torso' (the paper's)",
    )  # fmt: skip


def service_env(args: argparse.Namespace) -> dict[str, str]:
    """The planner's classifier frame (``--classifier-frame``), the executor's guarded moves
    (``--contact-stop``, ``--contact-force``), the simulator's grip (``--gripper-squeeze-rad``)
    and arm stiffness (``--arm-stiffness-scale``), the planner's held-object aim (``--held-aim``)."""
    env = {"LFD_PLANNER_CLASSIFIER_FRAME": args.classifier_frame, "LFD_EXECUTOR_CONTACT_STOP": "1" if args.contact_stop else "0"}
    env["LFD_SIM_GRIPPER_SQUEEZE_RAD"] = "" if args.gripper_squeeze_rad is None else f"{args.gripper_squeeze_rad:g}"
    env["LFD_EXECUTOR_CONTACT_FORCE_N"] = "" if args.contact_force is None else f"{args.contact_force:g}"
    env["LFD_SIM_ARM_STIFFNESS_SCALE"] = "" if args.arm_stiffness_scale is None else f"{args.arm_stiffness_scale:g}"
    env["LFD_PLANNER_HELD_AIM"] = "1" if args.held_aim else "0"
    return env


@dataclass
class Attempt:
    """One time the peg came down near the hole."""

    start_ns: int
    deepest_m: float = 0.0  #: how far the upright peg's bottom went below the table top (m; negative: above it)
    centre_off_m: float = 0.0  #: horizontal distance of the peg's centre from the hole's at the deepest point (m)
    inserted: bool = False  #: the peg, upright and within the hole's sides, went in by more than half the hole's depth

    def to_json(self) -> dict:
        return {"start_s": round(self.start_ns * 1e-9, 2), "inserted": self.inserted, "deepest_m": round(self.deepest_m, 4),
                "centre_off_m": round(self.centre_off_m, 4)}  # fmt: skip


@dataclass
class InsertionWatch:
    """The experimenter at the table (pure: fed ground-truth peg poses in time order).

    Puts the miss's error on once the gripper closes on the peg (:meth:`gripper`; or once the
    peg is lifted), before the robot asks where the hole is for the move over it; takes it off
    when the peg first comes down near the hole, and counts the attempts. :meth:`observe` and
    :meth:`gripper` return the error to send now (``None``: nothing to send)."""

    config: TaskConfig
    error_m: tuple[float, float, float]
    attempts: list[Attempt] = field(default_factory=list)
    error_on: bool = False
    error_cleared: bool = False
    _rest_z: float | None = None
    _down: bool = False
    _gripper_opened: bool = False

    def gripper(self, opening_m: float) -> tuple[float, float, float] | None:
        """The task arm's gripper opening now (m): the error goes on when it closes on the peg."""
        self._gripper_opened = self._gripper_opened or opening_m >= OPENED_M
        if self._gripper_opened and opening_m < GRASPING_M and not self.error_on and not self.error_cleared:
            self.error_on = True
            return self.error_m
        return None

    def observe(self, stamp_ns: int, torso_from_peg: np.ndarray) -> tuple[float, float, float] | None:
        hole = self.config.pose("hole")
        peg_in_hole = np.linalg.inv(hole) @ torso_from_peg[:, 3]
        bottom_m = float(peg_in_hole[2] - PEG_HALF_M[2])  # above the table top (the hole frame's z = 0), if upright
        off_m = float(np.hypot(peg_in_hole[0], peg_in_hole[1]))
        hx, hy = hole_half_extents_m()
        upright = bool(float(torso_from_peg[2, 2]) >= np.cos(MAX_TILT_RAD))
        in_hole = bool(upright and abs(peg_in_hole[0]) <= hx and abs(peg_in_hole[1]) <= hy and -bottom_m >= 0.5 * HOLE_DEPTH_M)
        if self._rest_z is None:
            self._rest_z = float(torso_from_peg[2, 3])
        send = None
        if not self.error_on and not self.error_cleared and torso_from_peg[2, 3] > self._rest_z + LIFTED_M:
            self.error_on, send = True, self.error_m
        lifted = self.error_on or self.error_cleared
        if not self._down and lifted and bottom_m <= DOWN_M and off_m <= NEAR_HOLE_M:
            self._down = True
            self.attempts.append(Attempt(start_ns=stamp_ns, deepest_m=-bottom_m, centre_off_m=off_m, inserted=in_hole))
            if self.error_on and not self.error_cleared:
                self.error_on, self.error_cleared, send = False, True, (0.0, 0.0, 0.0)
        elif self._down:
            attempt = self.attempts[-1]
            attempt.inserted = attempt.inserted or in_hole
            if upright and -bottom_m > attempt.deepest_m:
                attempt.deepest_m, attempt.centre_off_m = -bottom_m, off_m
            if bottom_m > UP_M:
                self._down = False
        return send

    def failure_reason(self, planner_detail: str) -> str:
        """Why a trial failed, from what was seen: the two wrong exits of a retry loop first
        (retrying after the peg was in; ending with it out)."""
        inserted = [k for k, a in enumerate(self.attempts) if a.inserted]
        if inserted and inserted[0] < len(self.attempts) - 1:
            return f"retried after an insertion (attempt {inserted[0] + 1} of {len(self.attempts)} was in); {planner_detail}"
        if not self.error_on and not self.error_cleared:
            return f"the peg was never lifted (a missed grasp); {planner_detail}"
        if not self.attempts:
            return f"the peg never came down near the hole; {planner_detail}"
        if not self.attempts[-1].inserted and planner_detail.startswith("done"):
            return f"gave up with the peg out after {len(self.attempts)} attempts; {planner_detail}"
        return f"after {len(self.attempts)} attempts: {planner_detail}"


def miss_error(seed: int, trial: int) -> tuple[float, float, float]:
    """The miss's error of trial ``trial``: horizontal, 1.5-2.5 cm, direction and size from the seed."""
    rng = np.random.default_rng([int(seed), 16, int(trial)])
    angle = float(rng.uniform(0.0, 2.0 * np.pi))
    size = float(rng.uniform(*MISS_ERROR_M))
    return (size * float(np.cos(angle)), size * float(np.sin(angle)), 0.0)


@dataclass
class InsertionOutcome:
    success: bool | None
    detail: str
    watch: InsertionWatch
    path: list[str] = field(default_factory=list)
    decisions: list[dict] = field(default_factory=list)


def send_miss_error(h: Harness, miss: str, stamp_ns: int, offset_m) -> None:
    """Put the first insertion's error on (or, zero, off): into perception's pose of the hole, or the head camera's."""
    if miss == "hole":
        h.client.perception_control(m.PerceptionControl(stamp_ns=stamp_ns, command="object_error", object=HOLE_OBJECT, offset_m=offset_m))
    else:
        h.client.sim_control(m.SimControl(stamp_ns=stamp_ns, command="camera_error", offset_m=offset_m))


def insertion_replay(h: Harness, config: TaskConfig, *, decisions: Inbox, method: m.SequencingMethod, error_m, timeout_s: float,
                     miss: str = MISSES[0], settle_s: float = 1.0) -> InsertionOutcome:  # fmt: skip
    """Ask the planner to perform the task while the :class:`InsertionWatch` works the miss's error."""
    h._drain(h.results)
    h._drain(decisions)
    event = h.client.event("replay_task", task=config.task, method=method)
    watch = InsertionWatch(config, tuple(error_m))
    end_ns, detail = None, ""
    for _topic, msg in h._messages(h.results, "during a peg-in-hole replay"):
        if isinstance(msg, m.PlannerStatus) and msg.stamp_ns >= event.stamp_ns and end_ns is None:
            if msg.state in ("done", "failed", "stopped"):
                end_ns, detail = msg.stamp_ns, f"{msg.state}: {msg.detail}"
        elif isinstance(msg, m.RobotState) and end_ns is None and (msg.stamp_ns - event.stamp_ns) * 1e-9 > timeout_s:
            h.stop_replay(f"trial timed out after {timeout_s:.0f} s")
            end_ns, detail = msg.stamp_ns, f"timed out after {timeout_s:.0f} s"
        elif isinstance(msg, m.RobotState) and end_ns is None and msg.stamp_ns >= event.stamp_ns:
            send = watch.gripper(getattr(msg, config.arm).gripper_opening_m)
            if send is not None:
                send_miss_error(h, miss, msg.stamp_ns, send)
        elif isinstance(msg, m.GroundTruthPoses) and msg.stamp_ns >= event.stamp_ns:
            peg = next((o for o in msg.objects if o.name == "peg"), None)
            if peg is None:
                raise ExperimentError("the ground truth has no peg")
            if end_ns is None:
                send = watch.observe(msg.stamp_ns, matrix_from_pose(peg.torso_from_object))
                if send is not None:
                    send_miss_error(h, miss, msg.stamp_ns, send)
            elif msg.stamp_ns >= end_ns + int(settle_s * 1e9):
                if watch.error_on:  # the replay ended before the peg came down: the next trial must start clean
                    send_miss_error(h, miss, msg.stamp_ns, (0.0, 0.0, 0.0))
                taken = decisions_since(decisions, event.stamp_ns)
                return InsertionOutcome(success=msg.success, detail=detail, watch=watch, path=decision_path(taken),
                                        decisions=[decision_record(d) for d in taken])  # fmt: skip
    raise ExperimentError("the simulator went quiet during a replay")


def body(h: Harness, args: argparse.Namespace, result: dict) -> None:
    """Demonstrate, segment, replay with a first insertion that misses; ``result`` is filled as each step finishes."""
    from sim.tasks import make_task

    task = make_task(TASK)
    paper = list(task.configuration_sets()["paper-demos"])
    if not 1 <= args.demos <= len(paper):
        raise ExperimentError(f"--demos is 1 to {len(paper)} (the paper's set)")
    demo_names = paper[: args.demos]
    result["task"] = TASK
    result["classifier_frame"] = args.classifier_frame
    result["held_aim"] = args.held_aim
    result["miss"] = args.miss
    result["contact_stop"] = bool(args.contact_stop)
    result["gripper_squeeze_rad"] = args.gripper_squeeze_rad
    result["arm_stiffness_scale"] = args.arm_stiffness_scale
    result["contact_force_n"] = args.contact_force
    result["missed_insertions"] = {name: int(task.configuration(name).params["missed_insertions"]) for name in demo_names}
    result["retry_style"] = args.retry_style
    phases = h.demonstrate(TASK, demo_names, teacher_seed=args.seed * 100, result=result, teacher_params={"retry_style": args.retry_style})
    seg = segment_and_score(h, args, TASK, phases, result)
    write_automata(seg, list(h.assembled_demonstrations().values()), args.method, args.out_dir, result)
    decisions = decision_inbox(h)
    trials: list[dict] = []
    result["trial_results"] = trials
    per_method = result.setdefault("methods", {})
    for k, name in enumerate(novel_configurations(args.seed, args.trials)):
        error_m = miss_error(args.seed, k)
        for method in args.method:
            h.reset_and_settle(TASK, name, args.perception_settle)
            out = insertion_replay(h, task.configuration(name), decisions=decisions, method=method, error_m=error_m,
                                   timeout_s=args.trial_timeout, miss=args.miss)  # fmt: skip
            success = bool(out.success)
            detail = out.detail if success else out.watch.failure_reason(out.detail)
            record = trial_record(name, success, detail, method=method)
            record.update({
                "attempts": len(out.watch.attempts),
                "attempt_outcomes": [a.to_json() for a in out.watch.attempts],
                "miss": args.miss,
                "miss_error_m": [round(v, 4) for v in error_m],
                "path": out.path,
                "decisions": out.decisions,
            })  # fmt: skip
            trials.append(record)
            tally = per_method.setdefault(method, {"trials": 0, "successes": 0, "through_the_loop": 0})
            tally["trials"] += 1
            tally["successes"] += success
            tally["through_the_loop"] += success and len(out.watch.attempts) > 1
            print(f"trial {k + 1}/{args.trials} {name} {method}: {'success' if success else 'FAILED'} after "
                  f"{len(out.watch.attempts)} attempts ({detail}; path {' -> '.join(out.path)})", file=sys.stderr)  # fmt: skip
