"""A replay of the assembly task on the stack with a person watching (paper 4.2.4; docs/algorithms.md section 8.9).

:func:`watched_replay` asks the planner to perform the task and feeds every robot state of the
replay to an :class:`~sim.teachers.assembly_corrections.AssemblyWatcher`. With ``correct``,
once the watcher calls the replay wrong (while the planner still runs it, or after it failed:
the segmenter keeps a failed replay's recording), the correction teacher takes over through
the bus as a person at the teleop console would: ``stop`` and ``demo_start`` flagged
``is_correction``, its end-effector targets (answering every robot state, as the executor's
lockstep with a demonstrator expects), ``demo_end``. The segmenter turns the recording into the
correction demonstration (the replay so far plus the person's part, section 1). Without
``correct`` the watcher only says what went wrong. The outcome: the task's predicate
``settle_s`` after the replay (or the correction) ended, the planner's last word, the nodes the
planner chose (its decisions) and the watcher's verdict.

With an ``assistant`` (:class:`~sim.teachers.assembly_assistant.AssemblyAssistant`, the paper's
operator who moves an object by at most 5 cm when a skill ends short), every robot state of the
replay is shown to it with the latest ground truth (what a person at the table sees), and each
assist it asks for goes to the simulator as an ``assist`` sim control; ``assists`` lists them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas import messages as m
from schemas import topics as T
from schemas.conversions import matrix_from_pose
from services.bus.node import Inbox
from sim.tasks.base import TaskConfig
from sim.teachers.assembly_assistant import AssemblyAssistant, Assist
from sim.teachers.assembly_corrections import AssemblyCorrectionTeacher, AssemblyWatcher, Verdict
from tools.experiments.harness import ExperimentError, Harness
from tools.teach_cmd import ObservedRobot

#: sim time the person keeps watching a replay the planner gave up on, for something to correct (s)
WATCH_AFTER_FAILURE_S = 2.0


@dataclass
class WatchedOutcome:
    success: bool | None
    detail: str  #: the planner's last status ('state: detail'), or the correction's
    path: list[str] = field(default_factory=list)  #: the nodes the planner chose, in order ('end' last when it got there)
    verdict: Verdict | None = None
    held: bool = False  #: the watcher saw the left gripper settle on the leg
    corrected: bool = False
    correction_id: str | None = None
    takeover_ns: int | None = None
    assists: list[Assist] = field(default_factory=list)  #: what the assistant moved, in order
    #: the planner's decisions, in order: node decided from, rule, chosen, candidates with distances
    decisions: list[dict] = field(default_factory=list)


def decision_inbox(h: Harness) -> Inbox:
    """The planner's decisions, for :func:`watched_replay` (one per experiment: subscriptions stay)."""
    return h.client.node.inbox([T.PLANNER_DECISION])


def watched_replay(
    h: Harness, config: TaskConfig, *, decisions: Inbox, method: m.SequencingMethod, correct: bool, timeout_s: float,
    settle_s: float = 1.0, teacher_seed: int = 0, assistant: AssemblyAssistant | None = None,
) -> WatchedOutcome:  # fmt: skip
    """See the module docstring."""
    h._drain(h.results)
    h._drain(decisions)
    event = h.client.event("replay_task", task=config.task, method=method)
    watcher = AssemblyWatcher(config)
    teacher: AssemblyCorrectionTeacher | None = None
    out = WatchedOutcome(success=None, detail="")
    over_ns, end_ns = None, None  #: when the planner gave up; when the trial ended
    seen: dict[str, object] = {}  #: name -> (4, 4) torso_from_object, the latest ground truth
    for _topic, msg in h._messages(h.results, "during a watched replay"):
        if isinstance(msg, m.PlannerStatus) and msg.stamp_ns >= event.stamp_ns and msg.state in ("done", "failed", "stopped"):
            if teacher is None and over_ns is None:
                over_ns = msg.stamp_ns
                if end_ns is None:  # (a replay stopped because the trial timed out keeps that as its detail)
                    out.detail = f"{msg.state}: {msg.detail}"
                    if msg.state == "done" or not correct:
                        end_ns = msg.stamp_ns
                    else:  # it gave up: the person takes over at the next state, unless the leg is held already
                        watcher.planner_gave_up(msg.stamp_ns, msg.detail)
        elif isinstance(msg, m.RobotState) and msg.stamp_ns >= event.stamp_ns:
            if end_ns is None and (msg.stamp_ns - event.stamp_ns) * 1e-9 > timeout_s:
                out.detail = out.detail or f"timed out after {timeout_s:.0f} s"
                end_ns = msg.stamp_ns
                if over_ns is None:  # the replay still runs: stop it, or the next trial's replay meets it
                    h.stop_replay(f"trial timed out after {timeout_s:.0f} s")
            robot = ObservedRobot(msg)
            verdict = watcher.observe(msg.stamp_ns, robot) if end_ns is None else watcher.verdict
            if assistant is not None and teacher is None and over_ns is None and end_ns is None:
                assist = assistant.observe(msg.stamp_ns, robot, seen)  # type: ignore[arg-type]
                if assist is not None:
                    h.client.sim_control(m.SimControl(stamp_ns=msg.stamp_ns, command="assist", object=assist.object, offset_m=assist.offset_m))
                    out.assists.append(assist)
            if correct and verdict is not None and teacher is None and end_ns is None:
                teacher = AssemblyCorrectionTeacher(config, homes=watcher.homes, seed=teacher_seed)
                out.corrected, out.correction_id, out.takeover_ns = True, teacher.demo_id, msg.stamp_ns
            if teacher is not None and not teacher.done:
                for item in teacher.step(msg.stamp_ns, robot):
                    if isinstance(item, m.TeleopEvent):
                        h.client.event(item.kind, arm=item.arm, task=item.task, demo_id=item.demo_id, is_correction=item.is_correction,
                                       stamp_ns=item.stamp_ns)  # fmt: skip
                    else:
                        h.client.target(item.arm, item.torso_from_tool, item.gripper_opening_m, stamp_ns=item.stamp_ns)
                if teacher.done:
                    end_ns = msg.stamp_ns
                    out.detail = f"corrected ({watcher.verdict.detail if watcher.verdict else ''}); " + (out.detail or "the planner was stopped")
            elif over_ns is not None and teacher is None and end_ns is None and (msg.stamp_ns - over_ns) * 1e-9 > WATCH_AFTER_FAILURE_S:
                end_ns = msg.stamp_ns  # failed, and the watcher saw nothing to correct
        elif isinstance(msg, m.GroundTruthPoses) and end_ns is None:
            seen = {o.name: matrix_from_pose(o.torso_from_object) for o in msg.objects}
        elif isinstance(msg, m.GroundTruthPoses) and msg.stamp_ns >= end_ns + int(settle_s * 1e9):
            out.success, out.verdict, out.held = msg.success, watcher.verdict, watcher.held
            taken = decisions_since(decisions, event.stamp_ns)
            out.path = decision_path(taken)
            out.decisions = [decision_record(d) for d in taken]
            return out
    raise ExperimentError("the simulator went quiet during a watched replay")


def decision_record(d: m.PlannerDecision) -> dict:
    """A decision as a trial keeps it: node, rule, chosen, each candidate's distance (None: not
    classified) and the nodes passed through on the way (only when there were any)."""
    out = {"node": d.node_id, "rule": d.rule, "chosen": d.chosen,
           "candidates": {c.node_id: None if c.distance is None else round(c.distance, 4) for c in d.candidates}}  # fmt: skip
    if d.passed:
        out["passed"] = list(d.passed)
    return out


def decision_path(decisions: list[m.PlannerDecision]) -> list[str]:
    """The nodes a replay went through, in order: each decision's passed-through nodes, then its chosen one."""
    return [node for d in decisions for node in (*d.passed, d.chosen)]


def decisions_since(inbox: Inbox, stamp_ns: int) -> list[m.PlannerDecision]:
    """The planner's decisions queued in ``inbox`` (:func:`decision_inbox`) stamped at or after
    ``stamp_ns``, in order; the inbox is emptied."""
    out = []
    while (item := inbox.get(0)) is not None:
        inbox.done()
        if isinstance(item[1], m.PlannerDecision) and item[1].stamp_ns >= stamp_ns:
            out.append(item[1])
    return out
