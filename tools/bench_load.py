"""`lfd bench load [--minutes M] [--factor F]`: every topic at F times its nominal rate, images
included, with the recorder running; loss, recorder lag and resident memory over time, as JSON.

Starts a private router and the recorder (its default settings: zstd, Foxglove channels);
one publisher process-side node sends a realistic message of every topic of the topic table
at ``factor x`` :data:`NOMINAL_RATE_HZ` (head-camera frames at their real size). Every few
seconds it samples the recorder's backlog (messages received and not yet written, from its
stats queryable) and the resident memory of the recorder, the router and itself. At the end
it stops the recorder (finishing the file) and counts, per topic, what was sent against what
the file holds.

Targets: zero loss; the recorder keeps up (its backlog stays below a second of traffic);
memory flat (the recorder's resident memory grows by less than 5 % over the second half).
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import psutil

from schemas import messages as m
from schemas import topics as T
from schemas.geometry import Pose
from services.bus.config import BusConfig
from services.bus.node import Node, query_stats
from services.recording import read_recording
from tools.local_bus import REPO_ROOT, PrivateRouter

#: messages per second of each topic in a running session (control at 100 Hz, camera 5 Hz)
NOMINAL_RATE_HZ: dict[str, float] = {
    T.CLOCK.key: 100.0,
    T.SIM_CONTROL.key: 0.1,
    T.PERCEPTION_CONTROL.key: 0.1,
    T.ROBOT_STATE.key: 100.0,
    T.JOINT_COMMAND.key: 100.0,
    T.EE_TARGET.key: 100.0,
    T.TELEOP_EVENT.key: 0.5,
    T.TELEOP_ACK.key: 1.0,
    T.HEAD_IMAGE.key: 5.0,
    T.OBJECT_POSES.key: 5.0,
    T.GROUND_TRUTH.key: 5.0,
    T.DEMONSTRATION.key: 0.05,
    T.SEGMENT_REQUEST.key: 0.02,
    T.SEGMENTER_PROGRESS.key: 2.0,
    T.SEGMENTATION.key: 0.02,
    T.TASK_FSA.key: 0.02,
    T.SKILL_REQUEST.key: 0.2,
    T.PLANNER_STATUS.key: 1.0,
    T.DMP_PLAN.key: 0.2,
    T.EXECUTOR_STATUS.key: 10.0,
    T.LOG.key: 1.0,
    T.PRESENCE.key: 0.05,
    T.RECORDING_GAP.key: 0.01,
}

#: a head-camera frame's compressed sizes (640 x 480 colour PNG and 16-bit depth PNG), bytes
COLOR_BYTES = 260_000
DEPTH_BYTES = 120_000

_POSE = [0.5, 0.1, -0.2, 0.0, 0.0, 0.0, 1.0]
_ARM_JOINTS = [f"joint_{i}" for i in range(17)]


def _pose() -> Pose:
    return Pose.from_list(_POSE)


def _trajectory(n: int) -> list[list[float]]:
    return [[0.5 + 0.001 * i, 0.1, -0.2, 0.0, 0.0, 0.0, 1.0, 0.04] for i in range(n)]


def _image(stamp_ns: int, rng: np.random.Generator) -> m.CameraImage:
    return m.CameraImage(
        stamp_ns=stamp_ns,
        intrinsics=m.CameraIntrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5),
        torso_from_camera=_pose(),
        color_encoding="png",
        color=rng.bytes(COLOR_BYTES),
        depth_encoding="png16",
        depth=rng.bytes(DEPTH_BYTES),
    )


def sample_messages() -> dict[str, Callable[[int], m.Message]]:
    """A realistic message of every topic, by key, stamped ``stamp_ns`` (the fuzzers mutate them)."""
    rng = np.random.default_rng(0)
    arm = m.ArmState(torso_from_tool=_pose(), gripper_opening_m=0.04)
    n_demo = 400  # 40 s at 10 Hz
    demo_seg = m.DemoSegmentation(
        demo_id="d0", arm="left", labels=[0] * 200 + [1] * 200, segments=[m.Segment(start=0, end=200, label=0, skill="left/0", frame="red_block"), m.Segment(start=200, end=400, label=1, skill="left/1", frame="torso")]
    )
    ref = m.ExemplarRef(demo_id="d0", arm="left", segment_index=0)
    out: dict[str, Callable[[int], m.Message]] = {
        T.CLOCK.key: lambda s: m.Clock(stamp_ns=s, control_period_ns=10_000_000, real_time_factor=1.0),
        T.SIM_CONTROL.key: lambda s: m.SimControl(stamp_ns=s, command="reset", task="pick-place", config="c1"),
        T.PERCEPTION_CONTROL.key: lambda s: m.PerceptionControl(stamp_ns=s, command="object_error", object="table", offset_m=(0.02, 0.0, 0.0)),
        T.ROBOT_STATE.key: lambda s: m.RobotState(
            stamp_ns=s, joint_names=_ARM_JOINTS, joint_positions_rad=[0.1] * 17, joint_velocities_rad_s=[0.0] * 17, left=arm, right=arm
        ),
        T.JOINT_COMMAND.key: lambda s: m.JointCommand(stamp_ns=s, joint_names=_ARM_JOINTS, joint_positions_rad=[0.1] * 17, left_gripper_opening_m=0.04, source="skill"),
        T.EE_TARGET.key: lambda s: m.EndEffectorTarget(stamp_ns=s, arm="left", torso_from_tool=_pose(), gripper_opening_m=0.04),
        T.TELEOP_EVENT.key: lambda s: m.TeleopEvent(stamp_ns=s, kind="stop", note="bench"),
        T.TELEOP_ACK.key: lambda s: m.TeleopAck(stamp_ns=s, event_id="e1", kind="stop", service="executor", accepted=True, detail="stopped"),
        T.HEAD_IMAGE.key: lambda s: _image(s, rng),
        T.OBJECT_POSES.key: lambda s: m.ObjectPoses(
            stamp_ns=s, objects=[m.ObjectPose(name=f"o{i}", torso_from_object=_pose(), visible=True, last_seen_ns=s, confidence=0.9, marker_ids=[i]) for i in range(3)]
        ),
        T.GROUND_TRUTH.key: lambda s: m.GroundTruthPoses(
            stamp_ns=s, task="pick-place", config="c1", objects=[m.GroundTruthObject(name=f"o{i}", torso_from_object=_pose()) for i in range(3)], success=False
        ),
        T.DEMONSTRATION.key: lambda s: m.Demonstration(
            stamp_ns=s,
            demo_id=f"d{s}",
            start_ns=0,
            end_ns=n_demo * 100_000_000,
            times_ns=[i * 100_000_000 for i in range(n_demo)],
            left=_trajectory(n_demo),
            right=_trajectory(n_demo),
            active_arm=["left"] * n_demo,
            object_poses={f"o{i}": [_POSE] * n_demo for i in range(3)},
        ),
        T.SEGMENT_REQUEST.key: lambda s: m.SegmentRequest(stamp_ns=s, request_id=f"r{s}"),
        T.SEGMENTER_PROGRESS.key: lambda s: m.SegmenterProgress(stamp_ns=s, request_id="r", phase="sampling", iteration=10, total_iterations=1000),
        T.SEGMENTATION.key: lambda s: m.Segmentation(
            stamp_ns=s, request_id="r", demos=[demo_seg] * 5, seed=0, chains=10, iterations=1000, log_probability=-3600.0, chain_log_probabilities=[-3600.0] * 10
        ),
        T.TASK_FSA.key: lambda s: m.TaskFSA(
            stamp_ns=s,
            fsa_id="f",
            variant="sequence",
            nodes=[m.FsaNode(node_id="start"), m.FsaNode(node_id="s0", skill="left/0", frame="red_block", exemplars=[ref]), m.FsaNode(node_id="end")],
            edges=[m.FsaEdge(source="start", target="s0", count=1), m.FsaEdge(source="s0", target="end", count=1)],
            start="start",
            end="end",
        ),
        T.SKILL_REQUEST.key: lambda s: m.SkillRequest(
            stamp_ns=s, request_id=f"q{s}", arm="left", skill="left/0", exemplar=ref, times_s=[0.1 * i for i in range(120)], trajectory=_trajectory(120), frame="red_block", frame_pose_at_demo_start=_pose(), frame_pose_now=_pose()
        ),
        T.PLANNER_DECISION.key: lambda s: m.PlannerDecision(
            stamp_ns=s, fsa_id="f", method="fsa-split", replay_id="p", step=0, node_id="start", rule="nearest-neighbour",
            candidates=[m.DecisionCandidate(node_id="s0", distance=0.2), m.DecisionCandidate(node_id="s1", distance=0.9)],
            chosen="s0", exemplar=ref, exemplar_distance=0.1, exemplar_candidates=2, request_id=f"q{s}", features=[0.1] * 40,
        ),
        T.PLANNER_STATUS.key: lambda s: m.PlannerStatus(stamp_ns=s, state="running", fsa_id="f", node_id="s0", detail="skill 1/3"),
        T.DMP_PLAN.key: lambda s: m.DmpPlan(stamp_ns=s, request_id="q", arm="left", dt_s=0.01, trajectory=_trajectory(1200), converged=True),
        T.EXECUTOR_STATUS.key: lambda s: m.ExecutorStatus(stamp_ns=s, state="executing", request_id="q", arm="left", progress=0.5),
        T.LOG.key: lambda s: m.LogLine(stamp_ns=s, service="bench", level="WARNING", logger="bench", message="a warning line", wall_time_s=1.0),
        T.PRESENCE.key: lambda s: m.Presence(stamp_ns=0, service="executor", instance="abc", alive=True, router="r"),
        T.RECORDING_GAP.key: lambda s: m.RecordingGap(stamp_ns=s, kind="router_back", detail="bench", wall_time_s=1.0),
    }
    missing = {t.key for t in T.TOPICS} - set(out)
    assert not missing, f"no sample message for {sorted(missing)}"
    return out


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=1.0, help="how long to publish, min")
    parser.add_argument("--factor", type=float, default=1.0, help="times every topic's nominal rate")
    parser.add_argument("--sample-s", type=float, default=5.0, help="memory and backlog sampling period, s")
    parser.add_argument("--out", type=Path, help="keep the recording in this folder (default: a temporary one)")


def log(text: str) -> None:
    print(f"bench load: {text}", file=sys.stderr, flush=True)


def count_recorded(paths: list[Path]) -> tuple[Counter[str], bool]:
    """Messages per topic in the files: from a finished file's summary statistics (an hour of
    camera frames does not fit in memory), else by reading it."""
    from mcap.reader import make_reader

    counts: Counter[str] = Counter()
    finished = True
    for path in paths:
        summary = None
        try:
            with open(path, "rb") as f:
                summary = make_reader(f).get_summary()
        except Exception:  # noqa: BLE001 - an unfinished file has no summary: read it instead
            summary = None
        if summary is None or summary.statistics is None:
            finished = False
            counts.update(msg.topic for msg in read_recording(path).messages)
            continue
        by_id = {cid: ch.topic for cid, ch in summary.channels.items()}
        for cid, n in summary.statistics.channel_message_counts.items():
            counts[by_id[cid]] += n
    return counts, finished


def _rss_mb(proc: psutil.Process) -> float:
    try:
        return round(proc.memory_info().rss / 1e6, 1)
    except psutil.Error:
        return float("nan")


def _growth(series: list[float]) -> float:
    """Relative growth of the second half: last quarter's mean over the second quarter's."""
    n = len(series)
    if n < 4:
        return 0.0
    a = float(np.mean(series[n // 4 : n // 2]))
    b = float(np.mean(series[3 * n // 4 :]))
    return round((b - a) / a, 4) if a > 0 else 0.0


def run(args: argparse.Namespace) -> int:
    factor, duration_s = args.factor, args.minutes * 60.0
    samples = sample_messages()
    rates = {key: NOMINAL_RATE_HZ[key] * factor for key in samples}
    with tempfile.TemporaryDirectory(prefix="lfd-bench-load-") as tmp, PrivateRouter() as router:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        recorder = subprocess.Popen(
            [sys.executable, "-m", "services.recorder", "--connect", router.endpoint, "--out", str(out), "--session", "load"],
            cwd=REPO_ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        router_proc = psutil.Process(router._proc.pid) if router._proc else None  # noqa: SLF001 - our own helper
        me = psutil.Process(os.getpid())
        sent: Counter[str] = Counter()
        timeline: list[dict[str, Any]] = []
        try:
            with Node("bench-load", BusConfig(connect=[router.endpoint])) as node:
                pubs = {t.key: node.publisher(t) for t in T.TOPICS}
                for key, pub in pubs.items():
                    if not pub.wait_for_subscribers(120):
                        raise SystemExit(f"lfd bench load: the recorder never subscribed to {key}: {recorder.stderr.read() if recorder.stderr else ''}")
                rec_proc = psutil.Process(recorder.pid)
                log(f"{len(pubs)} topics at {factor:g}x nominal ({sum(rates.values()):.0f} msgs/s) for {duration_s:.0f} s")
                t0 = time.monotonic()
                due = [(t0 + 1.0 / rates[key] * 0.5 if rates[key] < 1 else t0, key) for key in pubs]  # slow topics once early
                heapq.heapify(due)
                next_sample = t0
                stamp_period_ns = 10_000_000
                behind_s = 0.0
                while True:
                    now = time.monotonic()
                    if now - t0 >= duration_s:
                        break
                    if now >= next_sample:
                        stats = query_stats(node.session, "recorder", timeout_s=1.0)
                        total = sum(sent.values())
                        processed = stats[0]["processed"] if stats else None
                        timeline.append(
                            {
                                "t_s": round(now - t0, 1),
                                "sent": total,
                                "recorder_backlog": (total - processed) if processed is not None else None,
                                "recorder_rss_mb": _rss_mb(rec_proc),
                                "router_rss_mb": _rss_mb(router_proc) if router_proc else None,
                                "publisher_rss_mb": _rss_mb(me),
                            }
                        )
                        next_sample += args.sample_s
                    at, key = due[0]
                    if at > now:
                        time.sleep(min(at - now, 0.01))
                        continue
                    heapq.heapreplace(due, (at + 1.0 / rates[key], key))
                    behind_s = max(behind_s, now - at)
                    stamp = int((now - t0) * 1e9) // stamp_period_ns * stamp_period_ns
                    pubs[key].publish(samples[key](stamp))
                    sent[key] += 1
                t_end = time.monotonic()
                total = sum(sent.values())
                deadline = t_end + 120
                processed = 0
                while time.monotonic() < deadline:
                    stats = query_stats(node.session, "recorder", timeout_s=1.0)
                    processed = stats[0]["processed"] if stats else 0
                    if processed >= total:
                        break
                    time.sleep(0.05)
                drain_s = time.monotonic() - t_end
        finally:
            recorder.send_signal(signal.SIGINT)
            try:
                recorder.wait(120)
            except subprocess.TimeoutExpired:
                recorder.kill()
                recorder.wait()
        recorded, finished = count_recorded(sorted(out.glob("load*.mcap")))
        recorded = Counter({k: v for k, v in recorded.items() if k in rates})
        file_mb = sum(p.stat().st_size for p in out.glob("load*.mcap")) / 1e6
    loss = {key: sent[key] - recorded.get(key, 0) for key in sent if sent[key] != recorded.get(key, 0)}
    rss = [s["recorder_rss_mb"] for s in timeline]
    backlogs = [s["recorder_backlog"] for s in timeline if s["recorder_backlog"] is not None]
    rate = total / max(1e-9, t_end - t0)
    doc = {
        "benchmark": "load",
        "minutes": args.minutes,
        "factor": factor,
        "topics": len(rates),
        "sent": total,
        "sent_msgs_per_s": round(rate),
        "sent_by_topic": dict(sent),
        "recorded": sum(recorded.values()),
        "loss": sum(loss.values()),
        "loss_by_topic": loss,
        "publisher_max_behind_schedule_s": round(behind_s, 3),
        "recorder_backlog_max_msgs": max(backlogs, default=0),
        "recorder_lag_max_s": round(max(backlogs, default=0) / rate, 3) if rate else None,
        "recorder_drain_after_last_publish_s": round(drain_s, 3),
        "recorder_rss_growth_second_half": _growth(rss),
        "file_mb": round(file_mb, 1),
        "files_finished": finished,
        "timeline": timeline,
    }
    doc["targets"] = {
        "zero_loss": doc["loss"] == 0,
        "recorder_keeps_up": (doc["recorder_lag_max_s"] or 0) <= 1.0 and drain_s <= 2.0,
        "memory_flat": abs(doc["recorder_rss_growth_second_half"]) < 0.05,
    }
    print(json.dumps(doc, indent=2))
    return 0
