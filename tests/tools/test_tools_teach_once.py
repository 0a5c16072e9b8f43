"""teach_once's reset / perception gating, driven by a fake inbox and client (no bus)."""

from __future__ import annotations

from schemas import messages as m
from schemas.geometry import Pose
from tools.teach_cmd import teach_once

S = 1_000_000_000
TASK, CONFIG = "pick-place", "demo-2"


class _Config:
    task, name = TASK, CONFIG


class _Client:
    def __init__(self) -> None:
        self.controls: list[m.SimControl] = []

    def wait_for_target_consumers(self, timeout_s: float) -> bool:
        return True

    def wait_for_consumers(self, timeout_s: float) -> bool:
        return True

    def sim_control(self, control: m.SimControl) -> None:
        self.controls.append(control)


class _Inbox:
    def __init__(self, items: list[m.Message]) -> None:
        self.items = items

    def messages(self, stop, poll_s: float = 0.1, *, drain_on_stop: bool = True):
        for msg in self.items:
            yield "topic", msg


class _Teacher:
    """Done after ``steps`` steps; records the stamps it was stepped at."""

    def __init__(self, steps: int) -> None:
        self.steps, self.stamps, self.current_step = steps, [], 0

    @property
    def done(self) -> bool:
        return len(self.stamps) >= self.steps

    def step(self, stamp_ns: int, robot) -> list:
        self.stamps.append(stamp_ns)
        self.current_step = len(self.stamps)
        return []


def _state(stamp_ns: int) -> m.RobotState:
    arm = m.ArmState(torso_from_tool=Pose.from_list([0.5, 0.2, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.05)
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[],
                        left=arm, right=arm)


def _truth(stamp_ns: int, *, config: str = CONFIG, success: bool | None = None) -> m.GroundTruthPoses:
    return m.GroundTruthPoses(stamp_ns=stamp_ns, task=TASK, config=config, objects=[], success=success)


def _stream(*, perceived_after_state_ns: int) -> list[m.Message]:
    """Old scene, the reset at 1 s, states every 0.5 s; perception's poses of the image of
    2 s arrive (late) after the state of ``perceived_after_state_ns``."""
    items: list[m.Message] = [_truth(0, config="demo-1"), _state(S // 2), _truth(1 * S)]
    for stamp_ns in range(1 * S, 10 * S, S // 2):
        items.append(_state(stamp_ns))
        if stamp_ns == perceived_after_state_ns:
            items += [m.ObjectPoses(stamp_ns=int(1.5 * S), objects=[]), m.ObjectPoses(stamp_ns=2 * S, objects=[])]
        items.append(_truth(stamp_ns, success=stamp_ns >= 6 * S))
    return items


def test_the_teacher_starts_observe_s_after_the_reset_and_success_is_read_settle_s_after_the_end():
    client, teacher = _Client(), _Teacher(steps=3)
    outcome = teach_once(client, _Inbox(_stream(perceived_after_state_ns=4 * S)), teacher, _Config(),
                         observe_s=1.0, settle_s=1.0)
    assert [c.command for c in client.controls] == ["reset"] and client.controls[0].config == CONFIG
    assert outcome.reset_ns == 1 * S
    assert teacher.stamps == [2 * S, int(2.5 * S), 3 * S]
    assert outcome.start_ns == 2 * S and outcome.end_ns == 3 * S
    assert outcome.success is False  # the predicate at 4 s


def test_with_wait_for_perception_the_teacher_waits_for_poses_of_an_image_observe_s_after_the_reset():
    teacher = _Teacher(steps=2)
    outcome = teach_once(_Client(), _Inbox(_stream(perceived_after_state_ns=5 * S)), teacher, _Config(),
                         observe_s=1.0, settle_s=1.5, wait_for_perception=True)
    assert outcome.reset_ns == 1 * S
    assert outcome.start_ns == int(5.5 * S)  # the first state after the poses of the 2 s image
    assert teacher.stamps == [int(5.5 * S), 6 * S]
    assert outcome.success is True  # the predicate at 7.5 s


def test_a_demonstration_that_does_not_finish_times_out():
    outcome = teach_once(_Client(), _Inbox(_stream(perceived_after_state_ns=4 * S)), _Teacher(steps=100), _Config(),
                         observe_s=1.0, timeout_s=2.0)
    assert outcome.timed_out and outcome.start_ns == 2 * S and outcome.success is None
