"""The simulator service: the SAPIEN PR2 world on the bus.

Publishes the clock and robot state every control tick, head-camera frames and ground truth
(evaluation topic) at their rates; applies joint commands at the tick they are stamped for
(see :mod:`services.simulator.core`); obeys sim control.

Modes:

- ``realtime`` paces ticks to the wall clock (the only use of wall time here is pacing and
  transport retries, never logic);
- ``fast`` runs flat out;
- ``lockstep`` steps from sim time ``t`` only once it holds the executor's answer to the
  state of ``t``: a command stamped ``t + period`` received after that state was published
  (commands queued ahead of their tick are applied at it, but never count as an answer). The executor learns the mode from the clock
  (every clock message carries it) and, in lockstep, answers every state, with an empty
  ``hold`` command when it has nothing to move. A run is then reproducible: same
  task/config/seed plus the same command stream gives the same state stream, whatever the
  process speeds.

Lockstep start-up. A pub/sub bus gives no handshake: an executor that starts after the
simulator's first tick, or an answer lost while subscriptions were still propagating, would
leave the simulator waiting forever. So while it waits, the simulator re-announces the
current tick's clock every ``lockstep_resend_s`` (wall time; a transport retry, not logic).
An executor that sees a clock again answers again (its cached command for that tick, or a
hold when it never saw the tick's state: it cannot have had anything to move). Robot state
is never re-sent, so other consumers never see a state twice; a repeated clock (same stamp,
new seq) is harmless to them. The simulator also waits (``first_tick_wait_s``) for a robot
state subscriber before publishing its first tick, so early subscribers get tick 0.

Sim control (``schemas.messages.SimControl``):

- ``reset`` loads task/config/seed; the first tick is published at once, stamped one period
  after the last state (sim time is monotonic across resets); pending steps are dropped and
  the pause state is kept, so a paused reset stays paused at its first tick;
- ``pause`` stops ticking and announces a clock with ``paused=True`` at the current tick;
- ``step`` (only while paused) advances ``steps`` ticks, in lockstep still waiting for each
  answer; a step while running is ignored with a log line;
- ``resume`` restarts ticking (and realtime pacing from now); steps not yet taken are dropped;
- ``set_mode`` switches realtime/fast/lockstep and announces a clock with the new mode.

A refused control (unknown task, reset without a task, set_mode without a mode) is logged
and changes nothing.
"""

from __future__ import annotations

import argparse
import logging

from pydantic import ValidationError

from robot.errors import RobotError
from services.bus.cli import add_bus_args, bus_config_from_args, env_float, setup_logging
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.simulator.config import SimulatorConfig
from services.simulator.runner import SimulatorRunner
from sim.errors import SimError

log = logging.getLogger("simulator")


def main(cfg: SimulatorConfig) -> None:
    stop = stop_on_signals()
    with Node("simulator", cfg.bus) as node:
        runner = SimulatorRunner(cfg, node)
        log.info("simulator ready (%s mode, task %s)", cfg.mode, cfg.task or "none")
        runner.run(stop)
        core = runner.core
        log.info(
            "simulator stopped at t=%.2f s (%d late, %d stale and %d rejected commands; %d lockstep clock re-announcements)",
            core.now_ns * 1e-9,
            core.late_commands,
            core.stale_commands,
            core.rejected_commands,
            runner.lockstep_wait.announcements,
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.simulator", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--task", default="pick-place", help="task at start ('none' to wait for a reset)")
    parser.add_argument("--config", help="named configuration of the task")
    parser.add_argument("--seed", type=int, help="configuration sampler seed")
    parser.add_argument("--mode", choices=["realtime", "fast", "lockstep"], default="realtime")
    parser.add_argument("--paused", action="store_true", help="start paused at the first tick (then `step` or `resume`)")
    parser.add_argument("--camera-rate", type=float, default=5.0, help="Hz of sim time; 0 turns the camera off")
    parser.add_argument("--ground-truth-rate", type=float, help="Hz of sim time on the evaluation topic; 0 turns it off (default: the camera rate, or 5 Hz when the camera is off)")
    parser.add_argument("--gripper-squeeze-rad", type=float, default=env_float("LFD_SIM_GRIPPER_SQUEEZE_RAD"),
                        help="grip force: how far past the measured finger angle a closing gripper is driven (default 0.003; env LFD_SIM_GRIPPER_SQUEEZE_RAD)")
    parser.add_argument("--arm-stiffness-scale", type=float, default=env_float("LFD_SIM_ARM_STIFFNESS_SCALE"),
                        help="the arms' joint stiffness times this, damping times its square root (default 1; env LFD_SIM_ARM_STIFFNESS_SCALE)")
    parser.add_argument("--lockstep-resend", type=float, default=0.5, help="lockstep: re-announce the clock after this many wall seconds without an answer")
    args = parser.parse_args()
    setup_logging(args)
    ground_truth_rate = args.ground_truth_rate
    if ground_truth_rate is None:
        ground_truth_rate = args.camera_rate if args.camera_rate > 0 else 5.0
    try:
        cfg = SimulatorConfig(
            bus=bus_config_from_args(args),
            task=None if args.task == "none" else args.task,
            config=args.config,
            seed=args.seed,
            mode=args.mode,
            paused=args.paused,
            camera_rate_hz=args.camera_rate,
            ground_truth_rate_hz=ground_truth_rate,
            lockstep_resend_s=args.lockstep_resend,
            gripper_squeeze_rad=args.gripper_squeeze_rad,
            arm_stiffness_scale=args.arm_stiffness_scale,
        )
    except ValidationError as exc:
        raise SystemExit(f"simulator: bad settings: {exc.errors()[0]['loc'][0]}: {exc.errors()[0]['msg']}") from None
    try:
        main(cfg)
    except (BusError, SimError, RobotError) as exc:
        raise SystemExit(f"simulator: {exc}") from None
