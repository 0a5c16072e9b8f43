"""The simulator service on a real Zenoh router, as subprocesses with a real executor.

First the lockstep protocol without a bus (the simulator core's answer condition, the
executor core's answers to clocks and states), then over the bus. Covers: every mode publishes the clock and robot state at every control tick and ground
truth on the evaluation topic, with sim time monotonic across a reset; lockstep gives a
bit-identical state stream for the same configuration and command stream, whether the
executor starts before or after the simulator (the start-up case that used to deadlock);
a joint command acts at the tick it is stamped for (and one stamped for a reset episode is
dropped); pause, step, set_mode and bad controls behave as documented in
``services.simulator.__main__``.
"""

from __future__ import annotations

import contextlib
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from robot.model import ARM_JOINTS
from schemas import messages as m
from schemas import topics as T
from services.bus.config import BusConfig
from services.bus.node import Node, decode, live_processes
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore
from services.executor.skill_config import SkillConfig
from services.simulator.core import SimulatorCore
from sim.world import HOME_ARM_RAD, World
from tests.conftest import interrupt

REPO_ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 10_000_000
GROUND_TRUTH_HZ = 10.0
TIMEOUT_S = 90.0  # generous: the machine is shared (the only timing check is realtime's upper bound)
WATCHED = {t.key: t for t in (T.CLOCK, T.ROBOT_STATE, T.GROUND_TRUTH)}


@dataclass(frozen=True)
class Received:
    msg: m.Message
    wall_s: float  # arrival time, for the one pacing check of realtime mode


class Probe:
    """The test's own node: records clock, state and ground truth in arrival order (one
    wildcard subscription keeps the order across keys), and publishes sim control and joint
    commands like the teleop CLI and a second commander would."""

    def __init__(self, endpoint: str, logs: list[Path]) -> None:
        self.node = Node("test-sim-probe", BusConfig(connect=[endpoint]))
        self.logs = logs
        self.received: list[Received] = []
        self._cond = threading.Condition()
        self._control = self.node.publisher(T.SIM_CONTROL)
        self._commands = self.node.publisher(T.JOINT_COMMAND)
        self.node.subscribe_raw(T.ALL_TOPICS, self._on_sample)

    def _on_sample(self, key: str, payload: bytes) -> None:
        topic = WATCHED.get(key)
        msg = None if topic is None else decode(topic, payload)
        if msg is None:
            return
        with self._cond:
            self.received.append(Received(msg, time.monotonic()))
            self._cond.notify_all()

    def close(self) -> None:
        self.node.close()

    # ---------------------------------------------------------------- reading
    def mark(self) -> int:
        with self._cond:
            return len(self.received)

    def since(self, mark: int, kind: type[m.Message]) -> list:
        with self._cond:
            return [r.msg for r in self.received[mark:] if isinstance(r.msg, kind)]

    def wait_for(self, what: str, done: Callable[[], bool], timeout_s: float = TIMEOUT_S) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while not done():
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    tails = "\n".join(f"--- {p.name}:\n{p.read_text()[-2000:]}" for p in self.logs if p.exists())
                    last = [type(r.msg).__name__ + f"@{r.msg.stamp_ns}" for r in self.received[-5:]]
                    raise AssertionError(f"timed out waiting for {what}; last received {last}\n{tails}")
                self._cond.wait(min(remaining, 0.5))

    def states_until(self, mark: int, stamp_ns: int) -> list[m.RobotState]:
        """Robot states received after ``mark`` up to the first stamped ``stamp_ns`` or later."""
        self.wait_for(f"a robot state stamped {stamp_ns}", lambda: any(s.stamp_ns >= stamp_ns for s in self.since(mark, m.RobotState)))
        states = self.since(mark, m.RobotState)
        return [s for s in states if s.stamp_ns <= stamp_ns]

    def clock_where(self, mark: int, what: str, accept: Callable[[m.Clock], bool]) -> m.Clock:
        self.wait_for(what, lambda: any(accept(c) for c in self.since(mark, m.Clock)))
        return next(c for c in self.since(mark, m.Clock) if accept(c))

    # ---------------------------------------------------------------- writing
    def control(self, command: str, **fields: object) -> None:
        assert self._control.wait_for_subscribers(TIMEOUT_S), "the simulator never subscribed to sim control"
        self._control.publish(m.SimControl(stamp_ns=0, command=command, **fields))  # type: ignore[arg-type]

    def command(self, stamp_ns: int, joints: dict[str, float], *, left_gripper_m: float | None = None) -> None:
        assert self._commands.wait_for_subscribers(TIMEOUT_S), "the simulator never subscribed to joint commands"
        msg = m.JointCommand(
            stamp_ns=stamp_ns, joint_names=list(joints), joint_positions_rad=list(joints.values()), left_gripper_opening_m=left_gripper_m
        )
        self._commands.publish(msg)

    def wait_until_alive(self, service: str) -> None:
        deadline = time.monotonic() + TIMEOUT_S
        while not any(s == service for s, _ in live_processes(self.node.session, timeout_s=0.5)):
            assert time.monotonic() < deadline, f"{service} never joined the bus"


class Stack:
    """Service subprocesses on the test router; each is SIGINTed on exit and must exit 0
    without a traceback."""

    def __init__(self, endpoint: str, tmp_path: Path) -> None:
        self.endpoint = endpoint
        self.tmp_path = tmp_path
        tmp_path.mkdir(parents=True, exist_ok=True)
        self.logs: list[Path] = []
        self._procs: list[tuple[subprocess.Popen, Path]] = []

    def start(self, service: str, *args: str) -> subprocess.Popen:
        log_path = self.tmp_path / f"{service}-{len(self.logs)}.stderr"
        self.logs.append(log_path)
        with log_path.open("wb") as stderr:
            proc = subprocess.Popen(
                [sys.executable, "-m", f"services.{service}", "--connect", self.endpoint, *args],
                cwd=REPO_ROOT,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
            )
        self._procs.append((proc, log_path))
        return proc

    def simulator(self, mode: str, *extra: str) -> subprocess.Popen:
        return self.start(
            "simulator", "--mode", mode, "--config", "demo-1", "--camera-rate", "0",
            "--ground-truth-rate", str(GROUND_TRUTH_HZ), "--lockstep-resend", "0.2", *extra,
        )  # fmt: skip

    def stop(self) -> dict[Path, str]:
        """Stop the simulator first (the data source), then the rest; returns the logs."""
        failures = []
        for proc, log_path in sorted(self._procs, key=lambda p: "simulator" not in p[1].name):
            code = interrupt(proc)
            text = log_path.read_text()
            if code != 0 or "Traceback" in text:
                failures.append(f"{log_path.name} exited {code}:\n{text[-3000:]}")
        self._procs.clear()
        assert not failures, "\n".join(failures)
        return {p: p.read_text() for p in self.logs}


@contextlib.contextmanager
def stack_and_probe(endpoint: str, tmp_path: Path) -> Iterator[tuple[Stack, Probe]]:
    stack = Stack(endpoint, tmp_path)
    probe = Probe(endpoint, stack.logs)
    try:
        yield stack, probe
        stack.stop()
    finally:
        for proc, _ in stack._procs:  # only after a failure: do not leave processes behind
            proc.kill()
            proc.wait()
        probe.close()


def assert_every_tick(states: list[m.RobotState]) -> None:
    stamps = [s.stamp_ns for s in states]
    steps = {b - a for a, b in zip(stamps, stamps[1:])}
    assert steps == {PERIOD_NS}, f"robot state not at every control tick: steps {sorted(steps)[:5]} ns"


def joint(state: m.RobotState, name: str) -> float:
    return state.joint_positions_rad[state.joint_names.index(name)]


def trajectory(states: list[m.RobotState]) -> list[tuple]:
    """What must repeat bit for bit: joints, velocities, tool poses and grippers per tick."""
    return [
        (tuple(s.joint_positions_rad), tuple(s.joint_velocities_rad_s), s.left.model_dump_json(), s.right.model_dump_json())
        for s in states
    ]


# --------------------------------------------------------------------------- 0. the protocol, no bus


@pytest.fixture(scope="module")
def core() -> SimulatorCore:
    return SimulatorCore(World(camera=None), camera_rate_hz=0, ground_truth_rate_hz=0, mode="lockstep")


def hold(stamp_ns: int) -> m.JointCommand:
    return m.JointCommand(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], source="hold")


def test_lockstep_waits_for_an_answer_not_for_a_command_queued_ahead(core: SimulatorCore) -> None:
    core.reset("pick-place", config="demo-1")
    start = core.now_ns
    core.enqueue(hold(start))  # stamped for the reset tick: answers the previous episode
    assert core.stale_commands == 1 and core.queued_commands == 0
    core.enqueue(hold(start + 2 * PERIOD_NS))  # ahead of its tick
    assert not core.lockstep_ready()
    core.enqueue(hold(start + PERIOD_NS))  # the answer to the state of the reset tick
    assert core.lockstep_ready()
    core.tick()
    # The command for tick 2 arrived before the state of tick 1: applied at tick 2, but not an answer.
    assert core.has_command_for(start + 2 * PERIOD_NS) and not core.lockstep_ready()
    core.enqueue(hold(start + 2 * PERIOD_NS))
    assert core.lockstep_ready()
    assert core.late_commands == 0


def test_executor_answers_each_lockstep_tick_once_and_again_when_announced(kinematics) -> None:
    executor = ExecutorCore(kinematics, ExecutorConfig(), SkillConfig())
    world = SimulatorCore(World(camera=None), camera_rate_hz=0, ground_truth_rate_hz=0, mode="lockstep")
    first = dict(world.reset("pick-place", config="demo-1"))

    def commands(msg: m.Message) -> list[m.JointCommand]:
        return [x for t, x in executor.handle(msg) if t is T.JOINT_COMMAND]

    # A late executor: its first input is a re-announced clock of tick 0 -> a hold for tick 1.
    late = commands(first[T.CLOCK])
    assert [(c.stamp_ns, c.source, c.joint_names) for c in late] == [(PERIOD_NS, "hold", [])]
    assert commands(first[T.CLOCK]) == late, "announced again: the same answer"
    assert commands(first[T.ROBOT_STATE]) == [], "tick 0 is answered already"

    out = dict(world.tick())
    assert commands(out[T.CLOCK]) == [], "the state of this tick follows its clock"
    answer = commands(out[T.ROBOT_STATE])
    assert [c.stamp_ns for c in answer] == [2 * PERIOD_NS]
    assert commands(out[T.CLOCK]) == answer, "a re-announced clock gets the cached answer"

    # Switching into lockstep at a tick already handled in another mode: the announcement is answered.
    executor = ExecutorCore(kinematics, ExecutorConfig(), SkillConfig())
    realtime = out[T.CLOCK].model_copy(update={"mode": "realtime"})
    assert commands(realtime) == [] and commands(out[T.ROBOT_STATE]) == []
    assert [c.stamp_ns for c in commands(out[T.CLOCK])] == [2 * PERIOD_NS]

    # A new simulator (time back at 0) is answered afresh, not taken for repeats.
    assert [c.stamp_ns for c in commands(first[T.CLOCK])] == [PERIOD_NS]
    assert commands(first[T.ROBOT_STATE]) == []
    assert [c.stamp_ns for c in commands(out[T.ROBOT_STATE])] == [2 * PERIOD_NS]


# --------------------------------------------------------------------------- 1. modes


@pytest.mark.parametrize("mode", ["realtime", "fast", "lockstep"])
def test_simulator_publishes_every_tick_and_stays_monotonic_across_a_reset(router_endpoint: str, tmp_path: Path, mode: str) -> None:
    with stack_and_probe(router_endpoint, tmp_path) as (stack, probe):
        stack.start("executor")
        stack.simulator(mode)
        first = probe.clock_where(0, "the first clock", lambda c: True)
        assert first.mode == mode and first.control_period_ns == PERIOD_NS and not first.paused
        before = probe.states_until(0, first.stamp_ns + 60 * PERIOD_NS)
        mark = probe.mark()

        probe.control("reset", task="pick-place", seed=3)
        probe.wait_for("ground truth of the reset episode", lambda: any(g.config != "demo-1" for g in probe.since(mark, m.GroundTruthPoses)))
        reset_truth = next(g for g in probe.since(mark, m.GroundTruthPoses) if g.config != "demo-1")
        after_mark = probe.mark()
        probe.states_until(after_mark, reset_truth.stamp_ns + 30 * PERIOD_NS)
        states = probe.since(0, m.RobotState)
        clocks = probe.since(0, m.Clock)
        truths = probe.since(0, m.GroundTruthPoses)

    # Every tick, before and across the reset: the reset's first tick is one period after
    # the last state of the previous episode, so stamps stay strictly monotonic.
    states = [s for s in states if s.stamp_ns <= reset_truth.stamp_ns + 30 * PERIOD_NS]
    assert states[0].stamp_ns == 0, "tick 0 reached a subscriber that was there before the simulator"
    assert_every_tick(states)
    assert len(before) >= 61 and reset_truth.stamp_ns in {s.stamp_ns for s in states}
    assert {s.stamp_ns for s in states} <= {c.stamp_ns for c in clocks}, "a clock for every state"
    assert all(c.mode == mode for c in clocks)
    if mode != "lockstep":
        assert len(clocks) == len({c.stamp_ns for c in clocks}), "the clock repeats only in lockstep waits"

    # Ground truth on the evaluation topic at its rate of sim time within each episode.
    episode_1 = [g for g in truths if g.stamp_ns < reset_truth.stamp_ns]
    assert [g.stamp_ns for g in episode_1[:5]] == [i * 100_000_000 for i in range(5)]
    assert all(g.task == "pick-place" and g.config == "demo-1" for g in episode_1)
    assert {o.name for o in reset_truth.objects} >= {"red_block", "green_block"} and reset_truth.success is False
    later = [g for g in truths if g.stamp_ns > reset_truth.stamp_ns][:2]
    assert [g.stamp_ns - reset_truth.stamp_ns for g in later] == [100_000_000, 200_000_000]
    red_before = next(o for o in episode_1[0].objects if o.name == "red_block").torso_from_object.position
    red_after = next(o for o in reset_truth.objects if o.name == "red_block").torso_from_object.position
    assert red_before != red_after, "seed 3 places the blocks elsewhere than demo-1"

    if mode == "realtime":  # paced: never ahead of the wall clock (a loaded machine only slows it)
        received = [r for r in probe.received if isinstance(r.msg, m.RobotState) and 0 < r.msg.stamp_ns <= before[-1].stamp_ns]
        sim_s = (received[-1].msg.stamp_ns - received[0].msg.stamp_ns) * 1e-9
        wall_s = received[-1].wall_s - received[0].wall_s
        assert sim_s <= 1.25 * wall_s + 0.1, f"realtime ran {sim_s:.2f} s of sim time in {wall_s:.2f} s"


# --------------------------------------------------------------------------- 2. lockstep


def scripted_commands(probe: Probe, start_ns: int, ticks: int) -> None:
    """A fixed command stream queued ahead: the left arm swings its shoulder pan and elbow and
    opens the gripper, one command per tick from tick 2 after ``start_ns`` (tick 1 belongs to
    the executor's answer to the first state, the start-up case under test)."""
    pan, elbow = ARM_JOINTS["left"][0], ARM_JOINTS["left"][3]
    for k in range(2, ticks + 1):
        s = min(k / ticks, 1.0)
        probe.command(
            start_ns + k * PERIOD_NS,
            {pan: float(HOME_ARM_RAD["left"][0]) - 0.3 * s, elbow: float(HOME_ARM_RAD["left"][3]) + 0.4 * s},
            left_gripper_m=0.02 + 0.06 * s,
        )


def lockstep_run(router_endpoint: str, tmp_path: Path, *, executor_first: bool) -> tuple[list, list]:
    """States and ground truth of ticks 0..120 under :func:`scripted_commands`."""
    with stack_and_probe(router_endpoint, tmp_path) as (stack, probe):
        if executor_first:
            stack.start("executor")
            probe.wait_until_alive("executor")
            stack.simulator("lockstep", "--paused")  # paused at tick 0 until the commands are queued
            probe.clock_where(0, "the first clock", lambda c: c.stamp_ns == 0)
            scripted_commands(probe, 0, 80)
            probe.control("resume")
        else:
            stack.simulator("lockstep")
            # The simulator runs, publishes tick 0 and waits for an executor that is not there:
            # it re-announces the clock of tick 0 and does not step.
            probe.wait_for("re-announced clocks of tick 0", lambda: len([c for c in probe.since(0, m.Clock) if c.stamp_ns == 0]) >= 3)
            assert [s.stamp_ns for s in probe.since(0, m.RobotState)] == [0]
            scripted_commands(probe, 0, 80)
            stack.start("executor")  # joins late: learns lockstep and tick 0 from a re-announced clock
        states = probe.states_until(0, 120 * PERIOD_NS)
        probe.wait_for("ground truth of tick 120", lambda: any(g.stamp_ns >= 120 * PERIOD_NS for g in probe.since(0, m.GroundTruthPoses)))
        truths = [g for g in probe.since(0, m.GroundTruthPoses) if g.stamp_ns <= 120 * PERIOD_NS]
        logs = stack.stop()
    simulator_log = next(text for path, text in logs.items() if "simulator" in path.name)
    assert "0 late, 0 stale and 0 rejected commands" in simulator_log
    return states, truths


def test_lockstep_reproduces_the_state_stream_whichever_process_starts_first(router_endpoint: str, tmp_path: Path) -> None:
    late_states, late_truths = lockstep_run(router_endpoint, tmp_path / "late", executor_first=False)
    early_states, early_truths = lockstep_run(router_endpoint, tmp_path / "early", executor_first=True)
    assert_every_tick(late_states)
    assert len(late_states) == 121 and late_states[0].stamp_ns == 0
    pan = ARM_JOINTS["left"][0]
    assert joint(late_states[-1], pan) < joint(late_states[0], pan) - 0.2, "the command stream moved the arm"
    assert trajectory(late_states) == trajectory(early_states), "lockstep state streams differ"
    strip = [g.model_dump(exclude={"seq"}) for g in late_truths]
    assert strip == [g.model_dump(exclude={"seq"}) for g in early_truths] and len(strip) == 13


# --------------------------------------------------------------------------- 3. and 4. on one stack


@pytest.fixture(scope="module")
def lockstep_stack(router_endpoint: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Stack, Probe]]:
    """A paused lockstep simulator with an executor, shared by the control tests."""
    with stack_and_probe(router_endpoint, tmp_path_factory.mktemp("lockstep-stack")) as (stack, probe):
        stack.start("executor")
        probe.wait_until_alive("executor")
        stack.simulator("lockstep", "--paused")
        probe.clock_where(0, "the first clock", lambda c: True)
        yield stack, probe


def paused_reset(probe: Probe) -> tuple[int, int]:
    """Pause, reset to pick-place demo-1 (it stays paused); returns the first tick's stamp and
    the probe's mark just before the reset."""
    mark = probe.mark()
    probe.control("pause")
    probe.clock_where(mark, "a paused clock", lambda c: c.paused)
    mark = probe.mark()
    probe.control("reset", task="pick-place", config="demo-1")
    probe.wait_for("the reset's ground truth", lambda: bool(probe.since(mark, m.GroundTruthPoses)))
    return probe.since(mark, m.GroundTruthPoses)[0].stamp_ns, mark


def episode(probe: Probe, mark: int, start_ns: int, ticks: int) -> list[m.RobotState]:
    """The states of ticks 0..``ticks`` of the episode that started at ``start_ns``."""
    states = probe.states_until(mark, start_ns + ticks * PERIOD_NS)
    return [s for s in states if s.stamp_ns >= start_ns]


def test_joint_command_acts_at_the_tick_it_is_stamped_for(lockstep_stack: tuple[Stack, Probe]) -> None:
    _stack, probe = lockstep_stack
    pan = ARM_JOINTS["left"][0]
    target = {pan: float(HOME_ARM_RAD["left"][0]) - 0.3}

    start, mark = paused_reset(probe)
    probe.control("resume")
    baseline = episode(probe, mark, start, 20)

    start, mark = paused_reset(probe)
    probe.command(start, target)  # stamped for the reset tick: it answers the old episode, dropped
    probe.command(start + 10 * PERIOD_NS, target)
    probe.control("resume")
    moved = episode(probe, mark, start, 20)

    assert len(baseline) == len(moved) == 21
    assert_every_tick(moved)
    # Identical through the stamped tick (the state of tick 10 is the world before the
    # command's targets are set), different from the next tick on.
    assert trajectory(moved[:11]) == trajectory(baseline[:11])
    assert joint(moved[11], pan) < joint(baseline[11], pan)
    assert joint(moved[20], pan) < joint(baseline[20], pan) - 0.05


def test_pause_step_mode_and_bad_controls(lockstep_stack: tuple[Stack, Probe]) -> None:
    stack, probe = lockstep_stack
    mark = probe.mark()
    probe.control("pause")
    paused = probe.clock_where(mark, "a paused clock", lambda c: c.paused)
    p = paused.stamp_ns

    # step N advances exactly N ticks; nothing moves in between (the next step starts at +1).
    mark = probe.mark()
    probe.control("step", steps=5)
    probe.control("step", steps=3)
    stepped = probe.states_until(mark, p + 8 * PERIOD_NS)
    assert [s.stamp_ns - p for s in stepped] == [k * PERIOD_NS for k in range(1, 9)]
    assert all(c.paused and c.mode == "lockstep" for c in probe.since(mark, m.Clock))

    # set_mode while paused announces the new mode at once and keeps the pause.
    mark = probe.mark()
    probe.control("set_mode", mode="fast")
    announced = probe.clock_where(mark, "a clock announcing fast mode", lambda c: c.mode == "fast")
    assert announced.stamp_ns == p + 8 * PERIOD_NS and announced.paused
    probe.control("step", steps=2)
    stepped = probe.states_until(mark, p + 10 * PERIOD_NS)
    assert [s.stamp_ns - p for s in stepped] == [9 * PERIOD_NS, 10 * PERIOD_NS]

    # Refused controls change nothing and do not stop the simulator.
    probe.control("reset", task="no-such-task")
    probe.control("reset")
    probe.control("set_mode")
    mark = probe.mark()
    probe.control("step")
    assert [s.stamp_ns - p for s in probe.states_until(mark, p + 11 * PERIOD_NS)] == [11 * PERIOD_NS]

    # resume runs on from the next tick; step while running is ignored; realtime is paced.
    mark = probe.mark()
    probe.control("set_mode", mode="realtime")
    probe.control("resume")
    probe.control("step", steps=1000)
    running = probe.states_until(mark, p + 61 * PERIOD_NS)
    assert running[0].stamp_ns == p + 12 * PERIOD_NS
    assert_every_tick(running)
    arrivals = [r for r in probe.received[mark:] if isinstance(r.msg, m.RobotState) and r.msg.stamp_ns <= p + 61 * PERIOD_NS]
    sim_s = (arrivals[-1].msg.stamp_ns - arrivals[0].msg.stamp_ns) * 1e-9
    assert sim_s <= 1.25 * (arrivals[-1].wall_s - arrivals[0].wall_s) + 0.1, "realtime ran ahead of the wall clock"

    # Back into lockstep while running: the switch's clock announcement gets an answer, no stall.
    mark = probe.mark()
    probe.control("set_mode", mode="lockstep")
    switched = probe.clock_where(mark, "a lockstep clock", lambda c: c.mode == "lockstep")
    probe.states_until(mark, switched.stamp_ns + 30 * PERIOD_NS)
    mark = probe.mark()
    probe.control("pause")
    probe.clock_where(mark, "a paused clock", lambda c: c.paused)

    log = next(p for p in stack.logs if "simulator" in p.name).read_text()
    assert "sim control reset refused: unknown task 'no-such-task'" in log
    assert "reset needs a task" in log and "set_mode needs a mode" in log
    assert "step of 1000 ignored" in log
