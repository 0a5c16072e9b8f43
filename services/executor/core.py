"""The executor's logic: end-effector targets (teleop) and skill requests in, joint commands out.

Pure: no bus, no clock (the bus wiring is ``services/executor/__main__.py``).

One thread takes the inbox in bus order, so its outputs are a function of its ordered
inputs. Each robot state (one per control tick) yields at most one joint command, stamped
for the next tick.

Modes: teleop (the default: :class:`TeleopTracker`) and skill (a :class:`SkillRunner` started by
a skill request). While a skill runs, teleop targets are refused; when it ends, teleop starts
afresh from the measured arm (no ramp back to an old target). A stop event halts both: the
running skill holds its arm at the measured position on the next tick and ends, the teleop
tracker freezes and refuses targets and skill requests until ``resume``.

Lockstep (the mode is on every clock message; see ``services.simulator.__main__``): the
simulator steps from ``t`` only once it holds the answer to the state of ``t``, a command
stamped ``t + period``, so the executor answers every tick with one command, an empty
``hold`` when it has nothing to move. While it waits the simulator re-announces its clock:
a clock of the tick last answered gets the same command again (the first may have been
lost), and a clock of a tick whose state the executor never saw (it started late, or this is
its first input) or already handled in another mode (the mode just switched) gets a hold;
without a state there can be no target or skill to follow. Sim time going back (a new
simulator, a replay) starts this bookkeeping afresh. Everything is a function of the ordered
input stream, so a replay reproduces the re-sends too.

Lockstep with a demonstrator (``teleop.lockstep_waits_for_demonstrator``): between a
``demo_start`` and a ``demo_end`` event, the state of tick ``t`` is answered only once a
target stamped ``t`` or later has arrived, i.e. once the demonstrator has seen that state
and answered it (a scripted teacher answers every state). The target is followed from tick
``t + period`` on, whatever the load on the machine; without it a slow demonstrator's
targets arrive ticks late and the arm stalls, then rushes. A demonstrator that stops
answering is given up on after ``lockstep_demonstrator_patience`` re-announced clocks of
one tick (the executor then answers as usual until the next demonstration starts).
"""

from __future__ import annotations

import logging

from robot.kinematics import Pr2Kinematics
from schemas import messages as m
from schemas import topics as T
from services.executor.config import ExecutorConfig
from services.executor.skill import SkillAlreadyDone, SkillRefused, SkillRunner, plan_skill
from services.executor.skill_config import SkillConfig
from services.executor.teleop import TeleopTracker

log = logging.getLogger("executor")

Output = tuple[T.Topic, m.Message]


class ExecutorCore:
    """The executor's logic on its ordered input stream: ``handle(msg)`` returns what to publish."""

    def __init__(self, kinematics: Pr2Kinematics, config: ExecutorConfig, skill_config: SkillConfig) -> None:
        self.kinematics = kinematics
        self.config = config
        self.skill_config = skill_config
        self.tracker = TeleopTracker(kinematics, config.teleop)
        self.runner: SkillRunner | None = None
        self.control_period_ns: int | None = None
        self.lockstep = False
        self.last_state: m.RobotState | None = None
        self.last_clock_ns: int | None = None
        #: lockstep: the tick last answered and the command sent for it
        self.answered_ns: int | None = None
        self.answer: m.JointCommand | None = None
        #: lockstep demonstration: a demonstration is under way and its demonstrator answers ticks
        self.demonstrating = False
        #: the state held back until the demonstrator's target for it arrives, and its re-announcements
        self.pending_state: m.RobotState | None = None
        self.pending_resends = 0
        self.last_target_ns: int | None = None

    def handle(self, msg: m.Message) -> list[Output]:
        if isinstance(msg, (m.Clock, m.RobotState)) and self._time_went_back(msg.stamp_ns):
            log.info("sim time went back to %.3f s (a new simulator or a replay): lockstep answers start afresh", msg.stamp_ns * 1e-9)
            self.last_clock_ns = self.answered_ns = self.last_target_ns = None
            self.answer = self.last_state = self.pending_state = None
            self.pending_resends = 0
        if isinstance(msg, m.Clock):
            return self._on_clock(msg)
        if isinstance(msg, m.RobotState):
            return self._answer_state(msg)
        if isinstance(msg, m.EndEffectorTarget):
            if self.runner is not None:
                return [self._refusal(msg.stamp_ns, f"skill {self.runner.request_id} is running: target ignored", arm=msg.arm)]
            self.last_target_ns = msg.stamp_ns if self.last_target_ns is None else max(self.last_target_ns, msg.stamp_ns)
            out = self._status(self.tracker.on_target(msg))
            if self.pending_state is not None and msg.stamp_ns >= self.pending_state.stamp_ns:
                out += self._release_pending()
            return out
        if isinstance(msg, m.TeleopEvent):
            return self._on_event(msg)
        if isinstance(msg, m.SkillRequest):
            return self._on_request(msg)
        return []

    # ------------------------------------------------------------------ handlers

    def _on_clock(self, clock: m.Clock) -> list[Output]:
        self.control_period_ns = clock.control_period_ns
        self.lockstep = clock.mode == "lockstep"
        repeated = clock.stamp_ns == self.last_clock_ns
        self.last_clock_ns = clock.stamp_ns
        if not self.lockstep:
            return self._release_pending()
        if self.pending_state is not None and self.pending_state.stamp_ns == clock.stamp_ns:
            self.pending_resends += 1
            if self.pending_resends < self.config.teleop.lockstep_demonstrator_patience:
                return []  # still waiting for the demonstrator's answer to this tick
            log.warning(
                "no demonstrator target for tick %.3f s after %d clock re-announcements: not waiting for it again in this demonstration",
                clock.stamp_ns * 1e-9,
                self.pending_resends,
            )
            self.demonstrating = False
            return self._release_pending()
        if self.answered_ns == clock.stamp_ns and self.answer is not None:
            return [(T.JOINT_COMMAND, self.answer)]  # announced again: our answer may have been lost
        state_follows = not repeated and self.last_state is not None and self.last_state.stamp_ns < clock.stamp_ns
        if state_follows:
            return []  # a tick's state follows its clock, and gets the answer
        # The state of this tick was never seen (late start, first input) or already handled
        # without a command (the mode just switched to lockstep): nothing is moving, hold.
        self.answered_ns, self.answer = clock.stamp_ns, self._hold(clock.stamp_ns)
        return [(T.JOINT_COMMAND, self.answer)]

    def _time_went_back(self, stamp_ns: int) -> bool:
        seen = [t for t in (self.last_clock_ns, self.answered_ns, self.last_state and self.last_state.stamp_ns) if t is not None]
        return bool(seen) and stamp_ns < max(seen)

    def _waits_for_demonstrator(self, state: m.RobotState) -> bool:
        return (
            self.lockstep
            and self.demonstrating
            and self.runner is None
            and self.config.teleop.lockstep_waits_for_demonstrator
            and (self.last_target_ns is None or self.last_target_ns < state.stamp_ns)
        )

    def _release_pending(self) -> list[Output]:
        """Answer the state held back for the demonstrator (if any)."""
        state, self.pending_state, self.pending_resends = self.pending_state, None, 0
        return [] if state is None else self._answer_state(state, hold_back=False)

    def _answer_state(self, state: m.RobotState, *, hold_back: bool = True) -> list[Output]:
        """Handle a robot state; in lockstep make sure it gets exactly one command."""
        released = self._release_pending() if hold_back else []  # a newer state: the older one is answered first
        if hold_back and state.stamp_ns != self.answered_ns and self._waits_for_demonstrator(state):
            self.pending_state, self.pending_resends = state, 0
            return released
        if state.stamp_ns == self.answered_ns:
            # Already answered from its clock (this executor's first tick): update the measured
            # state and keep the answer sent, a hold (no target or skill can exist before a state).
            return released + [(t, x) for t, x in self._on_state(state) if t is not T.JOINT_COMMAND]
        out = self._on_state(state)
        commands = [x for t, x in out if t is T.JOINT_COMMAND]
        if self.lockstep and not commands:
            commands = [self._hold(state.stamp_ns)]
            out.append((T.JOINT_COMMAND, commands[0]))
        if commands:
            self.answered_ns, self.answer = state.stamp_ns, commands[-1]  # type: ignore[assignment]
        return released + out

    def _hold(self, stamp_ns: int) -> m.JointCommand:
        """The empty command answering the state of ``stamp_ns`` in lockstep."""
        period = self.control_period_ns or self.config.teleop.control_period_ns
        return m.JointCommand(stamp_ns=stamp_ns + period, joint_names=[], joint_positions_rad=[], source="hold")

    def _on_state(self, state: m.RobotState) -> list[Output]:
        self.last_state = state
        if self.runner is None:
            command = self.tracker.on_state(state, self.control_period_ns)
            return [] if command is None else [(T.JOINT_COMMAND, command)]
        tick = self.runner.on_state(state)
        out: list[Output] = []
        if tick.command is not None:
            out.append((T.JOINT_COMMAND, tick.command))
        if tick.status is not None:
            out.append((T.EXECUTOR_STATUS, tick.status))
        if self.runner.finished:
            log.info("skill %s %s (max tracking error %.4f rad)", self.runner.request_id, self.runner.phase, self.runner.max_tracking_error_rad)
            self.runner = None
            # Teleop resumes from the measured arm, not from its targets before the skill.
            self.tracker = TeleopTracker(self.kinematics, self.config.teleop, stopped=self.tracker.stopped)
        return out

    def _on_event(self, event: m.TeleopEvent) -> list[Output]:
        released: list[Output] = []
        if event.kind == "demo_start":
            self.demonstrating = True
        elif event.kind in ("demo_end", "stop"):
            self.demonstrating = False
            released = self._release_pending()
        return released + self._on_event_modes(event)

    def _on_event_modes(self, event: m.TeleopEvent) -> list[Output]:
        teleop_status = self.tracker.on_event(event)
        if self.runner is not None:
            skill_status = self.runner.on_event(event)
            if skill_status is not None:
                return [(T.EXECUTOR_STATUS, skill_status)]
        return self._status(teleop_status)

    def _on_request(self, req: m.SkillRequest) -> list[Output]:
        if self.tracker.stopped:
            return [self._refusal(req.stamp_ns, "stopped: send resume first", req=req)]
        if self.runner is not None:
            return [self._refusal(req.stamp_ns, f"busy with skill {self.runner.request_id}", req=req)]
        if self.last_state is None:
            return [self._refusal(req.stamp_ns, "no robot state yet", req=req)]
        try:
            plan = plan_skill(
                req, self.last_state, kinematics=self.kinematics, config=self.skill_config, control_period_ns=self.control_period_ns
            )
        except SkillAlreadyDone as exc:
            # An idle segment (or a goal the arm is already at): nothing to move, and nothing failed.
            done = m.ExecutorStatus(stamp_ns=req.stamp_ns, state="done", request_id=req.request_id, arm=req.arm, progress=1.0, detail=str(exc))
            return [(T.EXECUTOR_STATUS, done)]
        except SkillRefused as exc:
            log.warning("skill %s refused: %s", req.request_id, exc)
            return [self._refusal(req.stamp_ns, str(exc), req=req)]
        self.runner = SkillRunner(plan, self.skill_config)
        return [(T.DMP_PLAN, plan.dmp_plan_message(req.stamp_ns)), (T.EXECUTOR_STATUS, self.runner.start_status(req.stamp_ns))]

    # ------------------------------------------------------------------ helpers

    @staticmethod
    def _status(status: m.ExecutorStatus | None) -> list[Output]:
        return [] if status is None else [(T.EXECUTOR_STATUS, status)]

    @staticmethod
    def _refusal(stamp_ns: int, detail: str, *, req: m.SkillRequest | None = None, arm: m.Arm | None = None) -> Output:
        return (
            T.EXECUTOR_STATUS,
            m.ExecutorStatus(
                stamp_ns=stamp_ns,
                state="refused",
                request_id=None if req is None else req.request_id,
                arm=req.arm if req is not None else arm,
                detail=detail,
            ),
        )
