"""Regenerates ``pick-place-short.mcap``: a short real pick-place session, thinned to a small file.

    PYTHONPATH=. .venv/bin/python tests/data/viewer/make_session.py [--keep DIR]

1. ``lfd experiment pick-place --demos 5 --trials 1 --seed 1`` (the paper's 10 chains x 1000
   sweeps; seed 1 frames every segment, so the planner builds its automaton): the real stack
   (simulator in lockstep, perception, segmenter, planner, executor, recorder) records the
   teacher's five demonstrations, their segmentation and frames, the task automaton and one
   replay in a novel configuration;
2. the session's MCAP file is copied into this folder with the high-rate topics thinned: robot
   states at 5 Hz, head-camera images every 4 s, perceived and true object poses at 1 Hz (every
   one of them a recorded message, unchanged); the clock, joint commands, teleop targets and
   Foxglove channels are left out (the viewer does not draw them). Everything else (events,
   demonstrations, segmentation, automaton, statuses, plans) is kept whole.

The viewer tests (tests/viewer/test_viewer_rrd.py) draw it with ``lfd view`` and read the
``.rrd`` back. Takes 5-20 minutes (the experiment), the file about 1.5 MB.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[2]
sys.path.insert(0, str(REPO))

from schemas import topics as T  # noqa: E402
from services.recording import ChannelSpec, SessionWriter, read_recording  # noqa: E402

OUT_NAME = "pick-place-short"
#: topic -> keep one message per this many ns of sim time (None: drop the topic)
THINNED = {
    T.ROBOT_STATE.key: 200_000_000,
    T.HEAD_IMAGE.key: 4_000_000_000,
    T.OBJECT_POSES.key: 1_000_000_000,
    T.GROUND_TRUTH.key: 1_000_000_000,
    T.CLOCK.key: None,
    T.JOINT_COMMAND.key: None,
    T.EE_TARGET.key: None,
}


def thin(source: Path, directory: Path, session_id: str) -> Path:
    recording = read_recording(source)
    specs = [ChannelSpec(t.key, t.schema_name, t.model.model_json_schema()) for t in T.TOPICS]
    last: dict[str, int] = {}
    target = directory / f"{session_id}.mcap"
    target.unlink(missing_ok=True)
    with SessionWriter(directory=directory, session_id=session_id, channels=specs, rotate_size_bytes=1 << 40) as writer:
        for msg in recording.messages:
            if msg.topic not in T.BY_KEY:
                continue
            if msg.topic in THINNED:
                period = THINNED[msg.topic]
                if period is None or (msg.topic in last and msg.publish_time_ns - last[msg.topic] < period):
                    continue
                last[msg.topic] = msg.publish_time_ns
            writer.write(msg.topic, msg.data, log_time_ns=msg.log_time_ns, publish_time_ns=msg.publish_time_ns, sequence=msg.sequence)
    return target


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="run the experiment in this folder and keep it")
    parser.add_argument("--from-mcap", type=Path, help="thin this recorded session instead of running the experiment")
    args = parser.parse_args()
    if args.from_mcap:
        source = args.from_mcap
    else:
        work = args.keep or Path(tempfile.mkdtemp(prefix="lfd-viewer-fixture-"))
        cmd = [sys.executable, "-m", "tools.cli", "experiment", "pick-place", "--demos", "5", "--trials", "1",
               "--seed", "1", "--out", str(work)]
        print("$", " ".join(cmd), file=sys.stderr)
        subprocess.run(cmd, cwd=REPO, check=False)
        result = json.loads((work / "result.json").read_text())
        if result.get("error") or not result.get("successes"):
            raise SystemExit(f"the experiment did not replay the task: {result.get('error') or result.get('trial_results')}")
        source = Path(result["mcap"])
    target = thin(source, HERE, OUT_NAME)
    print(f"wrote {target} ({target.stat().st_size / 1e6:.2f} MB)", file=sys.stderr)
    if not args.keep and not args.from_mcap:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
