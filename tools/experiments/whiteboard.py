"""`lfd experiment whiteboard`: the paper's experiment 3 (section 3.3.3), the whiteboard survey.

The teacher demonstrates the survey as in the paper: two demonstrations in each of three
configurations of the checkboxes, the marker box (the pen's holder) and the board, then one that
picks the pen up and lifts it above the robot's head (a different task). Each checkbox is a
print with its own fiducial beside it, so perception sees the ``checkbox_robot`` frame wherever
the "robot" box is. The BP-AR-HMM segments the seven demonstrations; frames are detected among
the torso, the holder and the three checkboxes; the task is replayed (Algorithm 1) in novel
configurations. Success is the simulator's predicate: the X is drawn inside the "robot" box
and nothing inside the other two.

    lfd experiment whiteboard [--trials 10] [--seed S] [--demos 7] [--json OUT]

``--demos N`` takes the first N of the paper's seven (a short run). Writes ``<out>/result.json``
(the common layout, with the skills scored against the teacher's phases in ``paper_skills``),
``<out>/segmentation.png`` (the paper's Figure 9 analogue) and ``<out>/replay-<config>.png``
(Figure 10's: the head camera at the end of every skill of the first successful trial). Exit 0
when every trial succeeded.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from schemas import messages as m
from schemas import topics as T
from tools.experiments.harness import (
    ExperimentError,
    Harness,
    add_common_args,
    novel_configurations,
    segment_and_score,
    trial_record,
)
from tools.launcher import REPO_ROOT

TASK = "whiteboard"
DESCRIPTION = "the paper's experiment 3: the whiteboard survey learned from 7 demonstrations, replayed in novel configurations"


def register(parser: argparse.ArgumentParser) -> None:
    add_common_args(parser, trials=10)
    parser.add_argument("--demos", type=int, default=7, help="the first N of the paper's 7 demonstrations (default 7)")
    parser.add_argument("--no-figure", action="store_true", help="do not save the head camera's view of the first success")


class SkillSnapshots:
    """The head camera's image at the end of every skill of a replay (the paper's Figure 10)."""

    def __init__(self, h: Harness) -> None:
        self.inbox = h.client.node.inbox([T.HEAD_IMAGE, T.EXECUTOR_STATUS])
        self.latest: m.CameraImage | None = None
        self.frames: list[tuple[str, bytes]] = []

    def clear(self) -> None:
        """Forget everything so far: the next image is the replay's start."""
        self.poll()
        self.latest, self.frames = None, []

    def poll(self) -> None:
        while (item := self.inbox.get(0)) is not None:
            self.inbox.done()
            msg = item[1]
            if isinstance(msg, m.CameraImage):
                if self.latest is None and not self.frames:
                    self.frames.append(("start", msg.color))
                self.latest = msg
            elif isinstance(msg, m.ExecutorStatus) and msg.state == "done" and self.latest is not None:
                self.frames.append((msg.request_id or "", self.latest.color))

    def save(self, path: Path) -> Path | None:
        """One row of the frames (the start first), scaled to half size; None without frames."""
        import cv2

        if not self.frames:
            return None
        images = [cv2.imdecode(np.frombuffer(color, np.uint8), cv2.IMREAD_COLOR) for _, color in self.frames]
        images = [cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2)) for img in images if img is not None]
        cv2.imwrite(str(path), np.hstack(images))
        return path


def body(h: Harness, args: argparse.Namespace, result: dict) -> None:
    """Demonstrate, segment, replay; ``result`` is filled as each step finishes."""
    from sim.tasks import make_task

    names = list(make_task(TASK).configuration_sets()["paper-demos"])
    if not 2 <= args.demos <= len(names):
        raise ExperimentError(f"--demos must be 2 to {len(names)}")
    names = names[: args.demos]
    result["task"] = TASK
    phases = h.demonstrate(TASK, names, teacher_seed=args.seed * 100, result=result)
    segment_and_score(h, args, TASK, phases, result)
    snapshots = None if args.no_figure else SkillSnapshots(h)
    out_dir = Path(args.out or REPO_ROOT / "logs" / "experiments" / f"whiteboard-seed{args.seed}")
    trials: list[dict] = []
    result["trial_results"] = trials
    for k, name in enumerate(novel_configurations(args.seed, args.trials)):
        h.reset_and_settle(TASK, name, args.perception_settle)
        if snapshots is not None:
            snapshots.clear()
        success, detail = h.replay(TASK, timeout_s=args.trial_timeout)
        trials.append(trial_record(name, success, detail))
        print(f"trial {k + 1}/{args.trials} {name}: {'success' if success else 'FAILED'} ({detail})", file=sys.stderr)
        if snapshots is not None and success:
            snapshots.poll()
            saved = snapshots.save(out_dir / f"replay-{name}.png")
            if saved is not None:
                result["replay_figure"] = str(saved)
            snapshots = None
