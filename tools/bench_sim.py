"""`lfd bench sim`: speed of the simulated world and success of the scripted teachers (JSON).

Measures, on this machine:
- physics_ms_per_step: one physics step of the pick-place scene with the PR2 awake
  (gripper coupling and gravity compensation included), no rendering;
- render_ms_per_frame: one 640x480 RGB-D head-camera frame (after the shader warm-up, which
  is reported separately as first_render_s), and encode_ms_per_frame (PNG colour + 16-bit
  PNG depth);
- real_time_factor: sim time / wall time of a whole teacher demonstration with the camera
  rendered and encoded at --camera-hz (default 5 Hz) and IK at every control tick;
- teacher success per task over --configs seeded novel configurations (`seed-1000`...).

A small run (a smoke test): `--quick --configs 0 --rtf-sim-s 1` (no teacher-success section,
the real-time factor over the first sim second of the demonstration only).

Prints one JSON document on stdout; progress goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time

import numpy as np

logger = logging.getLogger(__name__)


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true", help="5 configurations per task, shorter timings")
    parser.add_argument("--configs", type=int, default=None,
                        help="seeded configurations per task (default 20, 5 with --quick; 0 skips teacher success)")
    parser.add_argument("--camera-hz", type=float, default=5.0, help="camera rate for the real-time factor (Hz)")
    parser.add_argument("--tasks", nargs="*", default=None, help="tasks to evaluate (default: every task with a teacher)")
    parser.add_argument("--rtf-sim-s", type=float, default=None,
                        help="measure the real-time factor over at most this much sim time (default: the whole demonstration)")


def _progress(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _physics_ms_per_step(world, ticks: int) -> float:
    from sim.world import HOME_ARM_RAD, JointTargets

    world.reset("pick-place", config="demo-1")
    commands = [
        JointTargets.for_arm("left", HOME_ARM_RAD["left"] + 0.2 * np.sin(0.02 * k), gripper_opening_m=0.04)
        for k in range(ticks)
    ]
    start = time.perf_counter()
    for command in commands:
        world.step(command)
    elapsed = time.perf_counter() - start
    return 1e3 * elapsed / (ticks * world.config.substeps)


def _render_timings(world, frames: int) -> dict[str, float]:
    from sim.camera import encode_color, encode_depth_png16

    world.reset("pick-place", config="demo-1")
    start = time.perf_counter()
    world.render()
    first = time.perf_counter() - start
    render, encode = [], []
    for _ in range(frames):
        world.step()
        t0 = time.perf_counter()
        frame = world.render()
        t1 = time.perf_counter()
        encode_color(frame.color)
        encode_depth_png16(frame.depth_m)
        t2 = time.perf_counter()
        render.append(t1 - t0)
        encode.append(t2 - t1)
    return {
        "first_render_s": round(first, 3),
        "render_ms_per_frame": round(1e3 * float(np.median(render)), 2),
        "encode_ms_per_frame": round(1e3 * float(np.median(encode)), 2),
    }


def _real_time_factor(world, kinematics, camera_hz: float, max_sim_s: float | None = None) -> dict[str, object]:
    from sim.camera import encode_color, encode_depth_png16
    from sim.teachers import make_teacher
    from sim.teachers.runner import run_teacher

    config = world.reset("pick-place", config="demo-1")
    teacher = make_teacher("pick-place", config, seed=0)
    period_ticks = max(1, int(round(1.0 / (camera_hz * world.config.control_period_s))))
    frames = [0]

    def on_tick(w) -> None:
        if w.tick % period_ticks == 0:
            frame = w.render()
            encode_color(frame.color)
            encode_depth_png16(frame.depth_m)
            frames[0] += 1

    start_ns = world.time_ns
    wall = time.perf_counter()
    limit = {} if max_sim_s is None else {"max_duration_s": max_sim_s}
    result = run_teacher(world, teacher, kinematics, settle_s=0.5, on_tick=on_tick, **limit)
    wall = time.perf_counter() - wall
    sim_s = (world.time_ns - start_ns) * 1e-9
    return {
        "real_time_factor": round(sim_s / wall, 3),
        "rtf_sim_s": round(sim_s, 2),
        "rtf_wall_s": round(wall, 2),
        "rtf_frames": frames[0],
        # a run cut short by --rtf-sim-s is not judged
        "rtf_run_success": None if max_sim_s is not None and result.timed_out else bool(result.success),
    }


def _teacher_success(world, kinematics, task: str, n: int) -> dict[str, object]:
    from sim.tasks import make_task
    from sim.teachers import make_teacher
    from sim.teachers.runner import run_teacher

    task_obj = make_task(task)
    names = [f"seed-{1000 + i}" for i in range(n)]
    results = []
    durations = []
    for i, name in enumerate(names):
        config = world.reset(task, config=name)
        run = run_teacher(world, make_teacher(task, config, seed=i), kinematics)
        results.append(bool(run.success))
        durations.append(run.demo_duration_s)
        _progress(f"  {task} {name}: {'ok' if run.success else 'FAILED'} ({run.demo_duration_s:.1f} s sim)")
    del task_obj
    return {
        "configs": n,
        "successes": int(sum(results)),
        "success_rate": round(sum(results) / n, 3),
        "failed": [name for name, ok in zip(names, results) if not ok],
        "demo_duration_s_mean": round(float(np.mean(durations)), 2),
        "demo_duration_s_min": round(float(np.min(durations)), 2),
        "demo_duration_s_max": round(float(np.max(durations)), 2),
    }


def run(args: argparse.Namespace) -> int:
    from robot.kinematics import Pr2Kinematics
    from sim.teachers import teacher_names
    from sim.world import World

    n_configs = int(args.configs) if args.configs is not None else (5 if args.quick else 20)
    if n_configs < 0 or args.camera_hz <= 0 or (args.rtf_sim_s is not None and args.rtf_sim_s <= 0):
        print("lfd bench sim: --configs must be >= 0, --camera-hz and --rtf-sim-s > 0", file=sys.stderr)
        return 2
    tasks = list(args.tasks) if args.tasks else list(teacher_names())
    unknown = sorted(set(tasks) - set(teacher_names()))
    if unknown:
        print(f"lfd bench sim: no teacher for {', '.join(unknown)} (known: {', '.join(teacher_names())})", file=sys.stderr)
        return 2
    kinematics = Pr2Kinematics()
    camera_world = World()
    physics_world = World(camera=None)
    report: dict[str, object] = {
        "benchmark": "sim",
        "timestep_s": physics_world.config.physics.timestep_s,
        "control_period_s": physics_world.config.control_period_s,
        "camera_hz": args.camera_hz,
    }
    _progress("physics step timing ...")
    report["physics_ms_per_step"] = round(_physics_ms_per_step(physics_world, 100 if args.quick else 500), 4)
    _progress("render timing ...")
    report.update(_render_timings(camera_world, 5 if args.quick else 20))
    _progress("real-time factor (teacher + IK + camera) ...")
    report.update(_real_time_factor(camera_world, kinematics, args.camera_hz, args.rtf_sim_s))
    report["teachers"] = {}
    for task in tasks if n_configs else []:
        _progress(f"teacher success: {task} over {n_configs} configurations ...")
        report["teachers"][task] = _teacher_success(physics_world, kinematics, task, n_configs)  # type: ignore[index]
    print(json.dumps(report, indent=2))
    return 0
