"""`lfd demo` (what `make demo` runs): the whole system once, end to end.

1. `lfd experiment pick-place`: start the stack, let the scripted teacher demonstrate the
   task in the paper's 5 configurations, segment the demonstrations, detect frames, and
   replay the task in a few novel configurations (every step recorded to MCAP);
2. `lfd replay SESSION.mcap --into perception --compare` and `... --into segmenter --compare`:
   fresh instances of those services, fed the recorded inputs, must reproduce the recorded
   outputs field for field.

Everything lands in one folder (default logs/demo): the MCAP recording, ``session.rrd`` (open
it with ``rerun session.rrd``), ``segmentation.png``, ``fsa.png``, ``result.json`` and
``report.md``, a short report of the figures; the last lines printed say where.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from tools.launcher import REPO_ROOT
from tools.session_report import write_report


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trials", type=int, default=3, help="novel configurations to replay the task in")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=REPO_ROOT / "logs" / "demo", help="output folder")


def _lfd(*args: str) -> int:
    print(f"\n$ lfd {' '.join(args)}", flush=True)
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT).returncode


def run(args: argparse.Namespace) -> int:
    result_path = args.out / "result.json"
    code = _lfd("experiment", "pick-place", "--trials", str(args.trials), "--seed", str(args.seed), "--out", str(args.out))
    try:
        result = json.loads(result_path.read_text())
    except (OSError, ValueError):
        print("lfd demo: the experiment left no result", file=sys.stderr)
        return 1
    compares = {}
    for service, what in (("perception", "the fiducial detections"), ("segmenter", "the demonstrations and the segmentation")):
        print(f"\nreplaying the recording into a fresh {service}: it must reproduce {what} exactly", flush=True)
        compares[service] = _lfd("replay", result["mcap"], "--into", service, "--compare")
    report = write_report(args.out.resolve(), result, compares)
    print("\nsummary")
    print(f"  demonstrations: {len(result.get('demonstrations', []))}, all segments framed: {result.get('all_segments_framed')}")
    print(f"  replays: {result.get('successes')} of {result.get('trials')} novel configurations succeeded")
    for service, rc in compares.items():
        print(f"  replay --into {service} --compare: {'identical' if rc == 0 else 'DIFFERENT'}")
    print(f"\neverything is in {args.out.resolve()}/")
    print(f"  {report.name}: the report of the figures below")
    print(f"  {Path(result['mcap']).name}: the recording (lfd inspect / lfd replay it)")
    print(f"  {Path(result.get('rrd') or 'session.rrd').name}: the session for Rerun; open it with: {result.get('rerun_command', 'rerun session.rrd')}")
    print(f"  {Path(result.get('figure') or 'segmentation.png').name}, {Path(result.get('fsa_figure') or 'fsa.png').name}: the segmentation (the paper's Figure 5) and the task automaton")
    return 0 if code == 0 and all(rc == 0 for rc in compares.values()) else 1
