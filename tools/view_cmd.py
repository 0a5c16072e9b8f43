"""`lfd view SESSION.mcap... [--out FILE.rrd] [--no-images]`: a recorded session drawn into a
Rerun recording, offline, by the live viewer's drawing code (:mod:`services.viewer.draw`).

The recording id is the session id of the MCAP file, so the file merges with what a live
viewer wrote for the same session. Open the result with ``rerun FILE.rrd``.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from schemas.messages import TaskFSA
from tools.launcher import REPO_ROOT


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, help="the session's MCAP file(s) (rotated parts in order)")
    parser.add_argument("--out", type=Path, help="the .rrd file to write (default: the first file's name with .rrd)")
    parser.add_argument("--no-images", action="store_true", help="leave the camera frames out (a smaller file)")
    parser.add_argument("--no-robot", action="store_true", help="tool frames only, no PR2 model")
    parser.add_argument("--robot-rate", type=float, default=25.0, help="re-pose the robot at most this often (Hz of sim time)")


@dataclass(frozen=True)
class ViewResult:
    path: Path
    session_id: str
    messages: int
    entities_logged: int
    seconds: float
    #: the session's last task automaton, if it has one
    fsa: TaskFSA | None = None


def rerun_command(path: Path) -> str:
    """How to open ``path``: ``rerun FILE`` (the viewer ships with this environment's rerun-sdk)."""
    binary = Path(sys.executable).parent / "rerun"
    return f"{binary if binary.exists() else 'rerun'} {path}"


def write_rrd(
    files: Sequence[Path],
    out: Path,
    *,
    images: bool = True,
    robot: bool = True,
    robot_rate_hz: float = 25.0,
    progress: bool = True,
) -> ViewResult:
    """Draw the recorded session ``files`` into ``out``; raises McapReadError on an unreadable file."""
    from pydantic import ValidationError
    from tqdm import tqdm

    from schemas.topics import BY_KEY
    from services.recording import SESSION_METADATA, read_recording
    from services.viewer.draw import DRAWN_TOPICS
    from services.viewer.scene import DEFAULT_MARKER_MAP, DEFAULT_OBJECT_SHAPES
    from services.viewer.session import SessionView, make_drawer, saving_recording

    started = time.monotonic()
    recording = read_recording(list(files))
    session_id = next(
        (r.metadata.get(SESSION_METADATA, {}).get("session_id") for r in recording.reports if r.metadata.get(SESSION_METADATA)),
        None,
    ) or Path(files[0]).stem
    drawn = {t.key for t in DRAWN_TOPICS}
    selected = [msg for msg in recording.messages if msg.topic in drawn]
    drawer = make_drawer(
        object_shapes=REPO_ROOT / DEFAULT_OBJECT_SHAPES,
        marker_map=REPO_ROOT / DEFAULT_MARKER_MAP,
        images=images,
        robot=robot,
        robot_rate_hz=robot_rate_hz,
    )
    view = SessionView(saving_recording(session_id, out), drawer)
    view.start()
    try:
        bar = tqdm(selected, desc=f"drawing {out.name}", unit="msg", disable=not progress, file=sys.stderr, mininterval=1.0)
        skipped = 0
        for recorded in bar:
            try:
                msg = BY_KEY[recorded.topic].model.model_validate_json(recorded.data)
            except ValidationError:
                skipped += 1  # another contract's message: drawn without it
                continue
            view.feed(msg)
    finally:
        view.close()
    if skipped:
        print(f"lfd view: {skipped} recorded messages do not validate against this build's schemas; left out", file=sys.stderr)
    return ViewResult(out, session_id, len(selected) - skipped, view.logged, time.monotonic() - started, drawer.fsa)


def run(args: argparse.Namespace) -> int:
    from services.recording import McapReadError

    out = args.out or args.files[0].with_suffix(".rrd")
    try:
        result = write_rrd(args.files, out, images=not args.no_images, robot=not args.no_robot, robot_rate_hz=args.robot_rate)
    except (McapReadError, OSError) as exc:
        print(f"lfd view: {exc}", file=sys.stderr)
        return 1
    size_mb = result.path.stat().st_size / 1e6
    print(
        f"wrote {result.path} ({size_mb:.1f} MB; session {result.session_id}, {result.messages} messages drawn in {result.seconds:.0f} s)\n"
        f"open it with: {rerun_command(result.path)}"
    )
    return 0
