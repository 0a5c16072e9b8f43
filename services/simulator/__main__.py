"""The simulator service: the SAPIEN PR2 world on the bus.

Publishes the clock and robot state every control tick, head-camera frames and ground truth
at their rates; applies joint commands at the tick they are stamped for; obeys sim control
(reset, pause, resume, step, mode). Modes: ``realtime`` paces ticks to the wall clock (the
only use of wall time: pacing, never logic), ``fast`` runs flat out, ``lockstep`` waits each
tick for the executor's command stamped for it, so a run is reproducible.
"""

from __future__ import annotations

import argparse
import logging
import time

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Inbox, Node, TypedPublisher
from services.bus.signals import stop_on_signals
from services.simulator.config import SimulatorConfig
from services.simulator.core import Output, SimulatorCore
from sim.camera import CameraConfig
from sim.errors import SimError
from sim.world import World

log = logging.getLogger("simulator")


class _Runner:
    def __init__(self, cfg: SimulatorConfig, node: Node) -> None:
        self.cfg = cfg
        self.core = SimulatorCore(
            World(camera=CameraConfig() if cfg.camera_rate_hz > 0 else None),
            camera_rate_hz=cfg.camera_rate_hz,
            ground_truth_rate_hz=cfg.ground_truth_rate_hz,
            color_encoding=cfg.color_encoding,
            mode=cfg.mode,
        )
        self.pubs: dict[str, TypedPublisher] = {t.key: node.publisher(t) for t in T.produced_by("simulator")}
        self.inbox: Inbox = node.inbox(T.consumed_by("simulator"))
        self.pending_steps = 0
        self._wall_t0: float | None = None
        self._sim_t0 = 0

    def publish(self, outputs: list[Output]) -> None:
        for topic, msg in outputs:
            if isinstance(msg, m.Clock):
                msg.real_time_factor = self._rtf()
            self.pubs[topic.key].publish(msg)

    def _rtf(self) -> float | None:
        if self._wall_t0 is None:
            return None
        wall = time.monotonic() - self._wall_t0
        return (self.core.now_ns - self._sim_t0) * 1e-9 / wall if wall > 0.5 else None

    def _restart_pacing(self) -> None:
        self._wall_t0 = time.monotonic()
        self._sim_t0 = self.core.now_ns

    def handle(self, msg: m.Message) -> None:
        if isinstance(msg, m.JointCommand):
            self.core.enqueue(msg)
            return
        if not isinstance(msg, m.SimControl):
            return
        try:
            if msg.command == "reset":
                if not msg.task:
                    raise SimError("reset needs a task")
                self.publish(self.core.reset(msg.task, config=msg.config, seed=msg.seed))
                self._restart_pacing()
            elif msg.command == "pause":
                self.core.paused = True
            elif msg.command == "resume":
                self.core.paused = False
                self._restart_pacing()
            elif msg.command == "step":
                self.pending_steps += msg.steps
            elif msg.command == "set_mode" and msg.mode:
                self.core.mode = msg.mode
                self._restart_pacing()
        except SimError as exc:
            log.error("sim control %s refused: %s", msg.command, exc)

    def drain(self, timeout_s: float | None) -> None:
        item = self.inbox.get(timeout_s)
        while item is not None:
            self.handle(item[1])
            self.inbox.done()
            item = self.inbox.get(0)

    def run(self, stop) -> None:
        if self.cfg.task:
            self.publish(self.core.reset(self.cfg.task, config=self.cfg.config, seed=self.cfg.seed))
            # The first frames must reach their consumers: wait for matches, then re-publish.
            self.pubs[T.ROBOT_STATE.key].wait_for_subscribers(2.0)
        self._restart_pacing()
        waited_since: float | None = None
        while not stop.is_set():
            if not self.core.loaded or (self.core.paused and self.pending_steps == 0):
                self.drain(0.05)
                continue
            if self.core.mode == "lockstep" and not self.core.paused:
                self.drain(0)
                if not self.core.has_command_for_now():
                    waited_since = waited_since or time.monotonic()
                    if time.monotonic() - waited_since > self.cfg.lockstep_warn_s:
                        log.warning("lockstep: waiting for the executor's command for t=%.2f s", self.core.now_ns * 1e-9)
                        waited_since = time.monotonic()
                    self.drain(0.01)
                    continue
                waited_since = None
            else:
                self.drain(0)
            if self.core.paused:
                self.pending_steps -= 1
            self.publish(self.core.tick())
            if self.core.mode == "realtime" and not self.core.paused:
                assert self._wall_t0 is not None
                due = self._wall_t0 + (self.core.now_ns - self._sim_t0) * 1e-9
                delay = due - time.monotonic()
                if delay > 0:
                    self.drain(delay)


def main(cfg: SimulatorConfig) -> None:
    stop = stop_on_signals()
    with Node("simulator", cfg.bus) as node:
        runner = _Runner(cfg, node)
        log.info("simulator ready (%s mode, task %s)", cfg.mode, cfg.task or "none")
        runner.run(stop)
        log.info(
            "simulator stopped at t=%.2f s (%d late and %d rejected commands)",
            runner.core.now_ns * 1e-9,
            runner.core.late_commands,
            runner.core.rejected_commands,
        )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.simulator", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--task", default="pick-place", help="task at start ('none' to wait for a reset)")
    parser.add_argument("--config", help="named configuration of the task")
    parser.add_argument("--seed", type=int, help="configuration sampler seed")
    parser.add_argument("--mode", choices=["realtime", "fast", "lockstep"], default="realtime")
    parser.add_argument("--camera-rate", type=float, default=5.0, help="Hz of sim time; 0 turns the camera off")
    args = parser.parse_args()
    setup_logging(args)
    try:
        main(
            SimulatorConfig(
                bus=bus_config_from_args(args),
                task=None if args.task == "none" else args.task,
                config=args.config,
                seed=args.seed,
                mode=args.mode,
                camera_rate_hz=args.camera_rate,
                ground_truth_rate_hz=args.camera_rate,
            )
        )
    except (BusError, SimError) as exc:
        raise SystemExit(f"simulator: {exc}") from None
