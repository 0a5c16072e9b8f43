"""`lfd teleop`: a person at a terminal. Events, jogs, sim control, and a keyboard mode.

    lfd teleop event demo_start --arm left --task pick-place
    lfd teleop event stop --correction          # halt the robot and start a correction
    lfd teleop event replay_task --method fsa-split   # perform the learned task
    lfd teleop jog --arm left --dz 0.02 --gripper 0.08
    lfd teleop sim reset --task pick-place --config demo-1
    lfd teleop perception object-error --object table --offset 0.02 0 0   # 0 0 0 clears it
    lfd teleop segment --chains 4 --iters 300
    lfd teleop keys --arm left                  # interactive jog on a live screen (tools/teleop_keys.py)

An event waits (``--ack-timeout``) for the acknowledgement of every service that acts on it
(``schemas.topics.TELEOP_ACTORS``), prints them, and exits 1 when nobody answered or one refused.
"""

from __future__ import annotations

import argparse
import sys
import typing

from schemas.messages import ARMS, PerceptionControl, SequencingMethod, SimControl, TeleopEventKind
from services.bus.cli import add_bus_args, bus_config_from_args
from services.bus.errors import BusError
from services.teleop.acks import no_answer
from services.teleop.client import TeleopClient, TeleopError
from services.teleop.jog import JogError, jog_pose
from tools.teleop_keys import run_keys

EVENT_KINDS = typing.get_args(TeleopEventKind)
METHODS = typing.get_args(SequencingMethod)


def register(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    sub = parser.add_subparsers(dest="action", required=True)

    ev = sub.add_parser("event", help="publish one teleop event")
    ev.add_argument("kind", choices=EVENT_KINDS)
    ev.add_argument("--arm", choices=ARMS)
    ev.add_argument("--task")
    ev.add_argument("--demo-id")
    ev.add_argument("--correction", action="store_true", help="flag the event as starting/being a correction")
    ev.add_argument("--note", default="")
    ev.add_argument("--method", choices=METHODS, help="replay_task: how the planner sequences the skills (default: its own)")
    ev.add_argument("--ack-timeout", type=float, default=5.0,
                    help="seconds to wait for the acknowledgements of the services that act on the event (default %(default)s)")

    jog = sub.add_parser("jog", help="move one tool relative to its measured pose")
    jog.add_argument("--arm", choices=ARMS, required=True)
    for axis in ("dx", "dy", "dz"):
        jog.add_argument(f"--{axis}", type=float, default=0.0, help="metres, torso axes")
    for axis in ("droll", "dpitch", "dyaw"):
        jog.add_argument(f"--{axis}", type=float, default=0.0, help="radians, tool axes")
    jog.add_argument("--gripper", type=float, help="gripper opening, metres (default: keep)")

    sim = sub.add_parser("sim", help="control the simulator")
    sim.add_argument("command", choices=["reset", "pause", "resume", "step", "mode", "assist", "camera-error"])
    sim.add_argument("--task")
    sim.add_argument("--config")
    sim.add_argument("--seed", type=int)
    sim.add_argument("--steps", type=int, default=1)
    sim.add_argument("--mode", choices=["realtime", "fast", "lockstep"])
    sim.add_argument("--object", help="with assist: the object moved by hand")
    sim.add_argument("--offset", type=float, nargs=3, metavar=("DX", "DY", "DZ"), help="with assist: metres, torso axes, at most 5 cm in all; with camera-error: how far the head "
                     "camera's reported position is off (0 0 0 clears it), at most 5 cm")

    per = sub.add_parser("perception", help="put an experiment's error into perception")
    per.add_argument("command", choices=["object-error"])
    per.add_argument("--object", required=True, help="the object whose reported pose is off")
    per.add_argument("--offset", type=float, nargs=3, required=True, metavar=("DX", "DY", "DZ"),
                     help="how far its reported position is off: metres, torso axes, at most 5 cm (0 0 0 clears it)")

    seg = sub.add_parser("segment", help="ask the segmenter to segment every demonstration")
    seg.add_argument("--chains", type=int)
    seg.add_argument("--iters", type=int)
    seg.add_argument("--seed", type=int)

    keys = sub.add_parser("keys", help="interactive keyboard jog")
    keys.add_argument("--arm", choices=ARMS, default="left")
    keys.add_argument("--step", type=float, default=0.01, help="metres per key press")
    keys.add_argument("--step-rad", type=float, default=0.05, help="radians per key press")
    keys.add_argument("--gripper-step", type=float, default=0.01, help="metres per key press")
    keys.add_argument("--ack-timeout", type=float, default=3.0, help="seconds after which an unanswered event is shown as such")


def run(args: argparse.Namespace) -> int:
    try:
        with TeleopClient(bus_config_from_args(args)) as client:
            return ACTIONS[args.action](client, args)
    except (BusError, TeleopError, JogError) as exc:
        print(f"lfd teleop: {exc}", file=sys.stderr)
        return 1


def _event(client: TeleopClient, args: argparse.Namespace) -> int:
    client.wait_for_consumers(3.0)
    try:
        client.wait_for_clock(2.0)
    except TeleopError:
        print("lfd teleop: no sim clock seen; stamping the event with 0", file=sys.stderr)
    msg = client.event(args.kind, arm=args.arm, task=args.task, demo_id=args.demo_id, is_correction=args.correction, note=args.note,
                       method=args.method)
    print(f"sent {msg.kind} at {msg.stamp_ns / 1e9:.3f} s")
    got = client.wait_for_acks(msg, args.ack_timeout)
    for ack in got.answers.values():
        print(f"  {ack.service}: {'ok' if ack.accepted else 'REFUSED'}, {ack.detail}")
    if got.missing:
        print(f"lfd teleop: {no_answer(got, args.ack_timeout)}", file=sys.stderr)
    if got.refused:
        print(f"lfd teleop: {msg.kind} refused by {' and '.join(a.service for a in got.refused)}", file=sys.stderr)
    return 1 if got.refused or not got.answers else 0


def _jog(client: TeleopClient, args: argparse.Namespace) -> int:
    state = client.robot_state()
    arm_state = getattr(state, args.arm)
    pose = jog_pose(arm_state.torso_from_tool, dxyz_m=(args.dx, args.dy, args.dz), drpy_rad=(args.droll, args.dpitch, args.dyaw))
    gripper = arm_state.gripper_opening_m if args.gripper is None else args.gripper
    client.wait_for_target_consumers(3.0)
    client.target(args.arm, pose, gripper, stamp_ns=state.stamp_ns)
    print(f"{args.arm} target {[round(v, 4) for v in pose.as_list()]} gripper {gripper:.3f} m")
    return 0


def _invalid(exc: ValueError) -> str:
    """The first reason a message was refused (pydantic's ValidationError lists them)."""
    return exc.errors()[0]["msg"] if hasattr(exc, "errors") else str(exc)


def _sim(client: TeleopClient, args: argparse.Namespace) -> int:
    command = {"mode": "set_mode", "camera-error": "camera_error"}.get(args.command, args.command)
    if command == "reset" and not args.task:
        print("lfd teleop: sim reset needs --task (and --config or --seed)", file=sys.stderr)
        return 2
    try:
        msg = SimControl(stamp_ns=0, command=command, task=args.task, config=args.config, seed=args.seed, steps=args.steps,
                         mode=args.mode, object=args.object, offset_m=tuple(args.offset) if args.offset else None)  # fmt: skip
    except ValueError as exc:  # pydantic's ValidationError: an assist without its object or offset, or too large
        print(f"lfd teleop: sim {args.command}: {_invalid(exc)}", file=sys.stderr)
        return 2
    client.sim_control(msg)
    print(f"sent sim {command}")
    return 0


def _perception(client: TeleopClient, args: argparse.Namespace) -> int:
    try:
        msg = PerceptionControl(stamp_ns=0, command="object_error", object=args.object, offset_m=tuple(args.offset))
    except ValueError as exc:  # pydantic's ValidationError: too large
        print(f"lfd teleop: perception {args.command}: {_invalid(exc)}", file=sys.stderr)
        return 2
    client.perception_control(msg)
    print(f"sent perception object_error {msg.object} {list(msg.offset_m)}")
    return 0


def _segment(client: TeleopClient, args: argparse.Namespace) -> int:
    try:
        client.wait_for_clock(2.0)
    except TeleopError:
        print("lfd teleop: no sim clock seen; stamping the request with 0", file=sys.stderr)
    msg = client.segment(chains=args.chains, iterations=args.iters, seed=args.seed)
    print(f"segment request {msg.request_id} sent")
    return 0


def _keys(client: TeleopClient, args: argparse.Namespace) -> int:
    return run_keys(client, args)


ACTIONS = {"event": _event, "jog": _jog, "sim": _sim, "perception": _perception, "segment": _segment, "keys": _keys}
