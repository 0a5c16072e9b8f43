"""`lfd experiment pick-place`: the paper's experiment 1 on the real stack.

Starts a private stack (router, recorder, simulator, perception, executor, segmenter,
planner) as local processes, lets the scripted teacher demonstrate the task in the task's
demonstration configurations (the paper's Figure 4), segments the demonstrations with the
BP-AR-HMM and detects frames, then replays the task (Algorithm 1) in novel configurations
drawn from the seed and reports, per trial, the simulator's success predicate. The
simulator runs in lockstep (``LFD_SIM_MODE`` overrides it), so a loaded machine slows the
experiment down but does not change what happens in it. Everything
goes through the bus and is recorded; the report names the MCAP file.

    lfd experiment pick-place [--demos 5] [--trials N] [--seed S] [--json OUT]

Writes ``<out>/result.json`` and ``<out>/segmentation.png`` (one coloured bar per skill per
demonstration, like the paper's Figure 5). Exit 0 when every trial succeeded.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import threading
import time
from pathlib import Path

import numpy as np

from schemas import messages as m
from schemas import topics as T
from services.bus.config import BusConfig
from services.bus.errors import BusError
from services.bus.node import Inbox
from services.teleop.client import TeleopClient, TeleopError
from tools.launcher import REPO_ROOT
from tools.local_bus import free_loopback_port
from tools.skill_recognition import PAPER_SKILL_FRAMES, Phase, phases_from_steps, phases_to_json, score_segmentation

log = logging.getLogger("experiment")

STACK = ["recorder", "simulator", "perception", "executor", "segmenter", "planner"]
TASKS = {"pick-place": "demo"}  # task -> its configuration set of demonstrations


class ExperimentError(RuntimeError):
    pass


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("task", choices=sorted(TASKS), help="the task")
    parser.add_argument("--demos", type=int, default=5, help="demonstrations, in the task's demonstration configurations")
    parser.add_argument("--trials", type=int, default=20, help="novel configurations to replay in")
    parser.add_argument("--seed", type=int, default=0, help="seed of the novel configurations and of the segmentation")
    parser.add_argument("--chains", type=int, default=10, help="BP-AR-HMM chains (the paper's protocol: 10)")
    parser.add_argument("--iters", type=int, default=1000, help="BP-AR-HMM sweeps per chain (the paper's protocol: 1000)")
    parser.add_argument("--out", type=Path, help="output folder (default logs/experiments/<task>-seed<S>)")
    parser.add_argument("--json", type=Path, help="also write the result JSON here")
    parser.add_argument("--perception-settle", type=float, default=1.5, help="sim seconds perception gets after a reset")
    parser.add_argument("--trial-timeout", type=float, default=150.0, help="sim seconds a replay may take")


def novel_configurations(seed: int, trials: int) -> list[str]:
    """Names (``seed-<n>``) of ``trials`` novel configurations drawn from ``seed``."""
    draws = np.random.SeedSequence([int(seed), 1]).generate_state(trials)
    return [f"seed-{int(d) % 1_000_000 + 10_000}" for d in draws]


class Harness:
    """The experimenter's view of the bus: one teleop client and ordered inboxes."""

    def __init__(self, client: TeleopClient) -> None:
        self.client = client
        self.world = client.node.inbox([T.ROBOT_STATE, T.GROUND_TRUTH, T.OBJECT_POSES])
        self.results = client.node.inbox([T.SEGMENTATION, T.SEGMENTER_PROGRESS, T.PLANNER_STATUS, T.ROBOT_STATE, T.GROUND_TRUTH])
        self.demonstrations = client.node.inbox([T.DEMONSTRATION])
        self.stop = threading.Event()

    def _drain(self, inbox: Inbox) -> None:
        while inbox.get(0) is not None:
            inbox.done()

    def segment(self, *, chains: int, iters: int, seed: int, timeout_s: float) -> m.Segmentation:
        self._drain(self.results)
        request = self.client.segment(chains=chains, iterations=iters, seed=seed)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            item = self.results.get(1.0)
            if item is None:
                continue
            self.results.done()
            msg = item[1]
            if isinstance(msg, m.SegmenterProgress) and msg.request_id == request.request_id:
                print(f"  segmenter: {msg.phase} {msg.iteration}/{msg.total_iterations} {msg.detail}", file=sys.stderr)
                if msg.phase == "failed":
                    raise ExperimentError(f"segmentation failed: {msg.detail}")
            elif isinstance(msg, m.Segmentation) and msg.request_id == request.request_id:
                return msg
        raise ExperimentError(f"no segmentation after {timeout_s:.0f} s")

    def assembled_demonstrations(self) -> dict[str, m.Demonstration]:
        """Demonstrations the segmenter has published so far, by demo_id."""
        out = {}
        while (item := self.demonstrations.get(0)) is not None:
            self.demonstrations.done()
            if isinstance(item[1], m.Demonstration):
                out[item[1].demo_id] = item[1]
        return out

    def reset_and_settle(self, task: str, config: str, settle_s: float) -> int:
        """Reset to ``config``; returns the sim time once perception has published the poses of
        an image taken ``settle_s`` after the reset (it may lag the simulator)."""
        from tools.teach_cmd import ResetWatch

        self._drain(self.world)
        self.client.sim_control(m.SimControl(stamp_ns=0, command="reset", task=task, config=config))
        watch = ResetWatch(task=task, config=config, settle_s=settle_s)
        for _topic, msg in self.world.messages(self.stop, poll_s=10.0, drain_on_stop=False):
            watch.feed(msg)
            if watch.perceived_ns is not None:
                return watch.perceived_ns
        raise ExperimentError("the simulator went quiet after a reset")

    def replay(self, task: str, *, timeout_s: float, settle_s: float = 1.0) -> tuple[bool | None, str]:
        """Ask the planner to perform the task; the predicate ``settle_s`` after it ends."""
        self._drain(self.results)
        event = self.client.event("replay_task", task=task)
        end_ns = None
        detail = ""
        for _topic, msg in self.results.messages(self.stop, poll_s=10.0, drain_on_stop=False):
            if isinstance(msg, m.PlannerStatus) and msg.stamp_ns >= event.stamp_ns:
                if msg.state in ("done", "failed", "stopped"):
                    end_ns, detail = msg.stamp_ns, f"{msg.state}: {msg.detail}"
            elif isinstance(msg, m.RobotState) and end_ns is None and (msg.stamp_ns - event.stamp_ns) * 1e-9 > timeout_s:
                return False, f"timed out after {timeout_s:.0f} s"
            elif isinstance(msg, m.GroundTruthPoses) and end_ns is not None and msg.stamp_ns >= end_ns + int(settle_s * 1e9):
                return msg.success, detail
        raise ExperimentError("the simulator went quiet during a replay")


def run(args: argparse.Namespace) -> int:
    from sim.errors import SimError
    from sim.tasks import make_task
    from tools import launcher_cmd

    try:
        task = make_task(args.task)
        demo_names = task.configuration_sets()[TASKS[args.task]][: args.demos]
    except SimError as exc:
        print(f"lfd experiment: {exc}", file=sys.stderr)
        return 2
    if args.demos < 1 or args.trials < 0:
        print("lfd experiment: needs at least one demonstration and a non-negative number of trials", file=sys.stderr)
        return 2
    out_dir = (args.out or REPO_ROOT / "logs" / "experiments" / f"{args.task}-seed{args.seed}").resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    session = f"{args.task}-seed{args.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    # Lockstep: every tick waits for the executor, and during a demonstration the executor
    # waits for the teacher, so the outcome does not depend on how loaded the machine is.
    os.environ.setdefault("LFD_SIM_MODE", "lockstep")
    up = argparse.Namespace(services=STACK, router=endpoint, session=session, timeout=180.0, logs=out_dir)
    if launcher_cmd.up(up) != 0:
        return 1
    result: dict = {"task": args.task, "seed": args.seed, "session": session}
    interrupted: KeyboardInterrupt | None = None
    try:
        with TeleopClient(BusConfig(connect=[endpoint], session_id=session)) as client:
            _experiment(Harness(client), task, demo_names, args, result)
    except (BusError, TeleopError, ExperimentError, SimError) as exc:
        print(f"lfd experiment: {exc}", file=sys.stderr)
        result["error"] = str(exc)
    except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: keep what was done so far
        result["error"] = "interrupted"
        interrupted = exc
    finally:
        launcher_cmd.down(argparse.Namespace(services=[], logs=out_dir))
    if "trial_results" in result:  # the trials done, also when the run stopped early
        result["trials"] = len(result["trial_results"])
        result["successes"] = sum(t["success"] for t in result["trial_results"])
    result["mcap"] = str(out_dir / f"{session}.mcap")
    if "segmentation" in result:
        result["figure"] = str(_plot(result["segmentation"], out_dir / "segmentation.png"))
    text = json.dumps(result, indent=1)
    (out_dir / "result.json").write_text(text)
    if args.json:
        args.json.write_text(text)
    print(json.dumps({k: result.get(k) for k in ("task", "seed", "successes", "trials", "all_segments_framed", "mcap", "figure", "error")}, indent=1))
    if interrupted is not None:
        raise interrupted
    return 0 if result.get("trials") and result.get("successes") == result.get("trials") else 1


def _experiment(h: Harness, task, demo_names, args: argparse.Namespace, result: dict) -> None:
    """Demonstrate, segment, replay; ``result`` is filled as each step finishes, so an
    experiment that fails or is interrupted still reports what it did."""
    from sim.teachers import make_teacher
    from tools.teach_cmd import teach_once

    states = h.world
    demos: list[dict] = []
    phases: dict[str, list[Phase]] = {}
    result["demonstrations"] = demos
    for i, name in enumerate(demo_names):
        config = task.configuration(name)
        teacher = make_teacher(args.task, config, seed=args.seed * 100 + i)
        print(f"demonstration {i + 1}/{len(demo_names)}: {name} (speed x{teacher.speed:.2f})", file=sys.stderr)
        outcome = teach_once(h.client, states, teacher, config, wait_for_perception=True)
        demos.append({"config": name, "success": outcome.success, "duration_s": round(outcome.duration_s, 2)})
        if not outcome.success:
            raise ExperimentError(f"the teacher failed its demonstration in {name}")
        steps = teacher.segments
        phases[teacher.demo_id] = phases_from_steps(
            [(stamp, steps[k].skill if k < len(steps) else "") for stamp, k in outcome.step_starts], outcome.end_ns or 0
        )
        result["phases"] = phases_to_json(phases)
    print(f"segmenting {len(demos)} demonstrations ({args.chains} chains x {args.iters} sweeps)", file=sys.stderr)
    seg = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=1800.0)
    segmentation = [
        {
            "demo_id": d.demo_id,
            "arm": d.arm,
            "segments": [{"start": s.start, "end": s.end, "label": s.label, "skill": s.skill, "frame": s.frame} for s in d.segments],
        }
        for d in seg.demos
    ]
    framed = all(s.frame is not None for d in seg.demos for s in d.segments)
    times = {demo_id: np.asarray(d.times_ns) for demo_id, d in h.assembled_demonstrations().items()}
    skills = score_segmentation(segmentation, phases, times, PAPER_SKILL_FRAMES.get(args.task, {}))
    print(f"paper skills recognised: {skills['recognised']}/{skills['phases']} phases", file=sys.stderr)
    result.update({
        "segmentation": segmentation,
        "segmentation_log_probability": seg.log_probability,
        "all_segments_framed": framed,
        "paper_skills": skills,
    })
    trials: list[dict] = []
    result["trial_results"] = trials
    for k, name in enumerate(novel_configurations(args.seed, args.trials)):
        h.reset_and_settle(args.task, name, args.perception_settle)
        success, detail = h.replay(args.task, timeout_s=args.trial_timeout)
        trials.append({"config": name, "success": bool(success), "detail": detail})
        print(f"trial {k + 1}/{args.trials} {name}: {'success' if success else 'FAILED'} ({detail})", file=sys.stderr)


def _plot(segmentation: list[dict], path: Path) -> Path:
    """One row per demonstration and arm, one coloured bar per segment (the paper's Figure 5)."""
    import cv2

    rows = [d for d in segmentation if d["segments"]]
    length = max((d["segments"][-1]["end"] for d in rows), default=1)
    scale, left, row_h, top = 4, 260, 34, 40
    width = left + length * scale + 20
    height = top + row_h * len(rows) + 20
    img = np.full((height, width, 3), 255, np.uint8)
    labels = sorted({s["label"] for d in rows for s in d["segments"]})
    palette = [tuple(int(c) for c in cv2.cvtColor(np.uint8([[[int(180 * i / max(1, len(labels))), 200, 230]]]), cv2.COLOR_HSV2BGR)[0, 0]) for i in range(len(labels))]
    colour = dict(zip(labels, palette))
    cv2.putText(img, "time (tenths of a second)", (left, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    for r, d in enumerate(rows):
        y = top + r * row_h
        cv2.putText(img, f"{d['demo_id'].split('/', 1)[-1][-30:]} {d['arm']}", (6, y + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        for s in d["segments"]:
            x0, x1 = left + s["start"] * scale, left + s["end"] * scale
            cv2.rectangle(img, (x0, y + 4), (x1, y + row_h - 6), colour[s["label"]], -1)
            cv2.putText(img, str(s["label"]), (x0 + 2, y + 21), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)
    return path
