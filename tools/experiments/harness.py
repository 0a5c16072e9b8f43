"""What every experiment shares: a private stack, the experimenter's view of the bus, the
result document, and the teacher's demonstrations.

:func:`run_experiment` starts a private stack (router, recorder, simulator, perception,
executor, segmenter, planner) as local processes with the simulator in lockstep
(``LFD_SIM_MODE`` overrides it), so a loaded machine slows an experiment down but does not
change what happens in it; runs the experiment's body against it through one
:class:`Harness`; takes the stack down (also on Ctrl-C / SIGTERM, and when the body fails)
and writes ``<out>/result.json`` with whatever the body had filled in. Everything goes
through the bus and is recorded; the result names the MCAP file. Beside it go the session
drawn for Rerun (``session.rrd``), the automaton's picture (``fsa.png``) and ``report.md``
(:mod:`tools.session_report`).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import threading
import time
from collections.abc import Callable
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
from tools.session_report import write_session_outputs
from tools.skill_recognition import Phase, phases_from_steps, phases_to_json

log = logging.getLogger("experiment")

#: the services every experiment runs
STACK = ["recorder", "simulator", "perception", "executor", "segmenter", "planner"]

Body = Callable[["Harness", argparse.Namespace, dict], None]


class ExperimentError(RuntimeError):
    """An experiment cannot go on; the message says why (it goes into result.json)."""


def add_common_args(parser: argparse.ArgumentParser, *, trials: int, chains: int = 10, iters: int = 1000) -> None:
    """The arguments every experiment takes."""
    parser.add_argument("--trials", type=int, default=trials, help="novel configurations to replay in")
    parser.add_argument("--seed", type=int, default=0, help="seed of the novel configurations and of the segmentation")
    parser.add_argument("--chains", type=int, default=chains, help="BP-AR-HMM chains (the paper's protocol: 10)")
    parser.add_argument("--iters", type=int, default=iters, help="BP-AR-HMM sweeps per chain (the paper's protocol: 1000)")
    parser.add_argument("--out", type=Path, help="output folder (default logs/experiments/<experiment>-seed<S>)")
    parser.add_argument("--json", type=Path, help="also write the result JSON here")
    parser.add_argument("--perception-settle", type=float, default=1.5, help="sim seconds perception gets after a reset")
    parser.add_argument("--trial-timeout", type=float, default=150.0, help="sim seconds a replay may take")


def novel_configurations(seed: int, trials: int) -> list[str]:
    """Names (``seed-<n>``) of ``trials`` novel configurations drawn from ``seed``."""
    draws = np.random.SeedSequence([int(seed), 1]).generate_state(trials)
    return [f"seed-{int(d) % 1_000_000 + 10_000}" for d in draws]


def trial_record(config: str, success: bool | None, detail: str, **extra) -> dict:
    """One entry of ``trial_results``: ``config``, ``success``, ``detail``, and ``reason`` when it failed."""
    record = {"config": config, "success": bool(success), "detail": detail, **extra}
    if not success:
        record["reason"] = detail or "the task's success predicate is false"
    return record


class Harness:
    """The experimenter's view of the bus: one teleop client and ordered inboxes.

    Nothing waits for ever: a wait on the stack's messages gives up (:class:`ExperimentError`)
    after ``quiet_s`` without any, and as soon as a service of the stack has been gone from
    the bus (the router's Presence) for ``recover_s`` without coming back (its supervisor
    restarts it within seconds)."""

    def __init__(self, client: TeleopClient, *, quiet_s: float = 180.0, recover_s: float = 120.0) -> None:
        self.client = client
        self.world = client.node.inbox([T.ROBOT_STATE, T.GROUND_TRUTH, T.OBJECT_POSES])
        self.results = client.node.inbox([T.SEGMENTATION, T.SEGMENTER_PROGRESS, T.PLANNER_STATUS, T.ROBOT_STATE, T.GROUND_TRUTH])
        self.demonstrations = client.node.inbox([T.DEMONSTRATION])
        self.stop = threading.Event()
        self.assembled: dict[str, m.Demonstration] = {}
        self.quiet_s, self.recover_s = quiet_s, recover_s
        #: a replay was stopped (it ran past its time): the executor refuses skills until a resume
        self.robot_stopped = False
        #: service -> when (monotonic) it left the bus, while it is gone
        self.lost: dict[str, float] = {}
        self._lost_lock = threading.Lock()
        client.node.subscribe(T.PRESENCE, self._on_presence)

    def _on_presence(self, _topic: T.Topic, presence: m.Presence) -> None:  # type: ignore[override]
        if presence.service not in T.SERVICES:
            return
        with self._lost_lock:
            if presence.alive:
                if self.lost.pop(presence.service, None) is not None:
                    print(f"  {presence.service} is back on the bus", file=sys.stderr)
            elif presence.service not in self.lost:
                self.lost[presence.service] = time.monotonic()
                print(f"  {presence.service} left the bus ({presence.service}/{presence.instance})", file=sys.stderr)

    def check_stack(self) -> None:
        """Raise when a service of the stack has been gone for longer than ``recover_s``."""
        now = time.monotonic()
        with self._lost_lock:
            gone = [(s, now - t) for s, t in self.lost.items() if now - t > self.recover_s]
        if gone:
            raise ExperimentError(", ".join(f"the {s} left the bus {age:.0f} s ago and is not back" for s, age in gone))

    def _messages(self, inbox: Inbox, what: str):  # noqa: ANN202 - a generator of (topic, message)
        """``inbox``'s messages in order, until the caller stops taking them; ExperimentError
        after ``quiet_s`` without one, or when a service is gone for good."""
        heard = time.monotonic()
        while not self.stop.is_set():
            item = inbox.get(1.0)
            self.check_stack()
            if item is None:
                if time.monotonic() - heard > self.quiet_s:
                    raise ExperimentError(f"{what}: nothing from the stack for {self.quiet_s:.0f} s")
                continue
            heard = time.monotonic()
            inbox.done()
            yield item
        raise ExperimentError(f"{what}: stopped")

    @staticmethod
    def _drain(inbox: Inbox) -> None:
        while inbox.get(0) is not None:
            inbox.done()

    def segment(self, *, chains: int, iters: int, seed: int, timeout_s: float, demo_ids: list[str] | None = None,
                library_demo_ids: list[str] | None = None) -> m.Segmentation:
        """Ask the segmenter to segment every demonstration so far (or ``demo_ids``; against the
        skill library of ``library_demo_ids``' segmentation when given); its progress goes to stderr."""
        from tools.progress import SegmenterProgressBar

        self._drain(self.results)
        request = self.client.segment(chains=chains, iterations=iters, seed=seed, demo_ids=demo_ids, library_demo_ids=library_demo_ids)
        deadline = time.monotonic() + timeout_s
        bar = SegmenterProgressBar()
        try:
            while time.monotonic() < deadline:
                item = self.results.get(1.0)
                if item is None:
                    continue
                self.results.done()
                msg = item[1]
                if isinstance(msg, m.SegmenterProgress) and msg.request_id == request.request_id:
                    bar.update(msg)
                    if msg.phase == "failed":
                        raise ExperimentError(f"segmentation failed: {msg.detail}")
                elif isinstance(msg, m.Segmentation) and msg.request_id == request.request_id:
                    return msg
        finally:
            bar.close()
        raise ExperimentError(f"no segmentation after {timeout_s:.0f} s")

    def assembled_demonstrations(self) -> dict[str, m.Demonstration]:
        """Every demonstration the segmenter has published so far, by demo_id."""
        while (item := self.demonstrations.get(0)) is not None:
            self.demonstrations.done()
            if isinstance(item[1], m.Demonstration):
                self.assembled[item[1].demo_id] = item[1]
        return dict(self.assembled)

    def stop_replay(self, note: str) -> None:
        """Stop the robot (``stop``: the planner gives the replay up, the executor holds): a trial
        that ran out of time, or it runs on into the next one. :meth:`resume_if_stopped` undoes it."""
        self.client.event("stop", note=note)
        self.robot_stopped = True

    def resume_if_stopped(self) -> None:
        """``resume`` after :meth:`stop_replay`: the executor refuses every skill until then."""
        if self.robot_stopped:
            self.client.event("resume", note="the next trial")
            self.robot_stopped = False

    def reset_and_settle(self, task: str, config: str, settle_s: float) -> int:
        """Reset to ``config`` (resuming a robot an earlier trial stopped); returns the sim time
        once perception has published the poses of an image taken ``settle_s`` after the reset
        (it may lag the simulator)."""
        from tools.teach_cmd import ResetWatch

        self.resume_if_stopped()
        self._drain(self.world)
        self.client.sim_control(m.SimControl(stamp_ns=0, command="reset", task=task, config=config))
        watch = ResetWatch(task=task, config=config, settle_s=settle_s)
        for _topic, msg in self._messages(self.world, "after a reset"):
            watch.feed(msg)
            if watch.perceived_ns is not None:
                return watch.perceived_ns
        raise ExperimentError("the simulator went quiet after a reset")

    def replay(self, task: str, *, timeout_s: float, settle_s: float = 1.0, method: m.SequencingMethod | None = None) -> tuple[bool | None, str]:
        """Ask the planner to perform the task (sequenced by ``method``, None: the planner's
        default); the predicate ``settle_s`` after it ends."""
        self._drain(self.results)
        event = self.client.event("replay_task", task=task, method=method)
        end_ns = None
        detail = ""
        last_ns = None  # not the event's stamp: that is the client's clock, which may be a tick ahead of the states queued
        for _topic, msg in self._messages(self.results, "during a replay"):
            if isinstance(msg, m.RobotState):
                if last_ns is not None and msg.stamp_ns < last_ns:  # sim time went back: a new simulator, the trial's world is gone
                    return False, f"the simulator restarted mid-trial (sim time went back from {last_ns * 1e-9:.2f} s to {msg.stamp_ns * 1e-9:.2f} s)"
                last_ns = msg.stamp_ns
            if isinstance(msg, m.PlannerStatus) and msg.state == "failed" and "left the bus" in msg.detail:
                return False, f"failed: {msg.detail}"  # the world it left behind says nothing about the skills
            if isinstance(msg, m.PlannerStatus) and msg.stamp_ns >= event.stamp_ns:
                if msg.state in ("done", "failed", "stopped"):
                    end_ns, detail = msg.stamp_ns, f"{msg.state}: {msg.detail}"
            elif isinstance(msg, m.RobotState) and end_ns is None and (msg.stamp_ns - event.stamp_ns) * 1e-9 > timeout_s:
                self.stop_replay(f"trial timed out after {timeout_s:.0f} s")  # or it runs on into the next trial
                return False, f"timed out after {timeout_s:.0f} s"
            elif isinstance(msg, m.GroundTruthPoses) and end_ns is not None and msg.stamp_ns >= end_ns + int(settle_s * 1e9):
                return msg.success, detail
        raise ExperimentError("the simulator went quiet during a replay")

    def demonstrate(self, task_name: str, config_names: list[str], *, teacher_seed: int, result: dict,
                    teacher_params: dict | None = None) -> dict[str, list[Phase]]:  # fmt: skip
        """The task's teacher demonstrates it in each configuration, through the bus; returns the
        teacher's phases by demo_id and fills ``result["demonstrations"]`` / ``result["phases"]``.
        ``teacher_params``: added to each configuration's parameters for the teacher (its style;
        the simulator resets to the named configuration as it is)."""
        from dataclasses import replace

        from sim.tasks import make_task
        from sim.teachers import make_teacher
        from tools.teach_cmd import teach_once

        task = make_task(task_name)
        demos: list[dict] = result.setdefault("demonstrations", [])
        phases: dict[str, list[Phase]] = {}
        for i, name in enumerate(config_names):
            config = task.configuration(name)
            if teacher_params:
                config = replace(config, params={**config.params, **teacher_params})
            teacher = make_teacher(task_name, config, seed=teacher_seed + i)
            print(f"demonstration {i + 1}/{len(config_names)}: {name} (speed x{teacher.speed:.2f})", file=sys.stderr)
            outcome = teach_once(self.client, self.world, teacher, config, wait_for_perception=True)
            demos.append({"config": name, "demo_id": teacher.demo_id, "success": outcome.success, "duration_s": round(outcome.duration_s, 2)})
            if not outcome.success:
                raise ExperimentError(f"the teacher failed its demonstration in {name}")
            steps = teacher.segments
            phases[teacher.demo_id] = phases_from_steps(
                [(stamp, steps[k].skill if k < len(steps) else "", steps[k].arm if k < len(steps) else None)
                 for stamp, k in outcome.step_starts],
                outcome.end_ns or 0,
            )
            result["phases"] = {**result.get("phases", {}), **phases_to_json({teacher.demo_id: phases[teacher.demo_id]})}
        return phases


def segment_and_score(h: Harness, args: argparse.Namespace, task: str, phases: dict[str, list[Phase]], result: dict) -> m.Segmentation:
    """Segment every demonstration so far (``args.chains`` x ``args.iters``, seed ``args.seed``),
    score it against the teacher's ``phases`` (:func:`tools.skill_recognition.score_segmentation`
    with the task's skill frames) and put both into ``result`` (``segmentation``, its log
    probability, ``all_segments_framed``, ``paper_skills``)."""
    from tools.skill_recognition import PAPER_SKILL_FRAMES, score_segmentation

    print(f"segmenting {len(phases)} demonstrations ({args.chains} chains x {args.iters} sweeps)", file=sys.stderr)
    seg = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=1800.0)
    segmentation = segmentation_json(seg)
    times = {demo_id: np.asarray(d.times_ns) for demo_id, d in h.assembled_demonstrations().items()}
    skills = score_segmentation(segmentation, phases, times, PAPER_SKILL_FRAMES.get(task, {}))
    print(f"the teacher's skills recognised: {skills['recognised']}/{skills['phases']} phases", file=sys.stderr)
    result.update({
        "segmentation": segmentation,
        "segmentation_log_probability": seg.log_probability,
        "all_segments_framed": all(s.frame is not None for d in seg.demos for s in d.segments),
        "paper_skills": skills,
    })  # fmt: skip
    return seg


def segmentation_json(seg: m.Segmentation) -> list[dict]:
    """The segments of every demonstration and arm, as result.json keeps them."""
    return [
        {
            "demo_id": d.demo_id,
            "arm": d.arm,
            "segments": [{"start": s.start, "end": s.end, "label": s.label, "skill": s.skill, "frame": s.frame} for s in d.segments],
        }
        for d in seg.demos
    ]


def run_experiment(name: str, args: argparse.Namespace, body: Body, *, stack: list[str] = STACK, env: dict[str, str] | None = None) -> int:
    """Start the stack, run ``body``, stop the stack, write result.json (see the module docstring).
    ``env``: environment variables the services start with (an experiment's settings of them).
    Exit 0 when every trial succeeded."""
    from sim.errors import SimError
    from tools import launcher_cmd

    if args.trials < 0:
        print("lfd experiment: the number of trials cannot be negative", file=sys.stderr)
        return 2
    out_dir = (args.out or REPO_ROOT / "logs" / "experiments" / f"{name}-seed{args.seed}").resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    args.out_dir = out_dir  # where the body writes files of its own
    session = f"{name}-seed{args.seed}-{time.strftime('%Y%m%d-%H%M%S')}"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    os.environ.setdefault("LFD_SIM_MODE", "lockstep")
    os.environ.update(env or {})
    up = argparse.Namespace(services=stack, router=endpoint, session=session, timeout=180.0, logs=out_dir)
    if launcher_cmd.up(up) != 0:
        return 1
    result: dict = {"experiment": name, "seed": args.seed, "session": session}
    interrupted: KeyboardInterrupt | None = None
    try:
        with TeleopClient(BusConfig(connect=[endpoint], session_id=session)) as client:
            body(Harness(client), args, result)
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
        result["figure"] = str(plot_segmentation(result["segmentation"], out_dir / "segmentation.png"))
    write_session_outputs(out_dir, result)  # session.rrd, fsa.png, report.md
    text = json.dumps(result, indent=1)
    (out_dir / "result.json").write_text(text)
    if args.json:
        args.json.write_text(text)
    summary = ("experiment", "seed", "successes", "trials", "all_segments_framed", "mcap", "figure", "rrd", "report", "error")
    print(json.dumps({k: result.get(k) for k in summary}, indent=1))
    if interrupted is not None:
        raise interrupted
    return 0 if result.get("trials") and result.get("successes") == result.get("trials") else 1


def plot_segmentation(segmentation: list[dict], path: Path) -> Path:
    """One row per demonstration and arm, one coloured bar per segment (the paper's Figure 5)."""
    import cv2

    rows = [d for d in segmentation if d["segments"]]
    length = max((d["segments"][-1]["end"] for d in rows), default=1)
    scale, left, row_h, top = 4, 260, 34, 40
    width = left + length * scale + 20
    height = top + row_h * len(rows) + 20
    img = np.full((height, width, 3), 255, np.uint8)
    labels = sorted({s["label"] for d in rows for s in d["segments"]})
    palette = [
        tuple(int(c) for c in cv2.cvtColor(np.uint8([[[int(180 * i / max(1, len(labels))), 200, 230]]]), cv2.COLOR_HSV2BGR)[0, 0])
        for i in range(len(labels))
    ]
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


def write_automata(seg, demos: list, methods: list[str], out_dir, result: dict) -> None:
    """The automaton of each FSA method as ``lfd fsa build`` writes it (the planner builds the same
    from the same data), under ``<out>/<method>/``; a summary in ``result["fsa"]``."""
    from services.planner.config import FsaConfig
    from services.planner.errors import PlannerError
    from tools.fsa_cmd import VARIANTS, write_fsa_outputs

    for method in methods:
        if method not in VARIANTS:
            continue
        try:
            summary = write_fsa_outputs(seg, demos, variant=method, alpha=FsaConfig().alpha, out_dir=out_dir / method)
        except PlannerError as exc:
            summary = {"error": str(exc)}
        result.setdefault("fsa", {})[method] = summary
        for line in summary.get("splits", []):
            print(f"  {method} split {line['line']}", file=sys.stderr)
