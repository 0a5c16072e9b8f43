"""`lfd markers [--task NAME] [--shapes] [--out FILE]`: the simulated tasks' marker map (for
perception) or object shapes (for the viewer).

Writes (or prints) which object carries which ArUco marker and where, in the format
``python -m services.perception --marker-map FILE`` reads. Without ``--task`` the map holds
every task's objects (what ``deploy/marker-map.json`` holds). With ``--shapes`` it writes the
objects' boxes instead, the format ``python -m services.viewer --object-shapes FILE`` reads
(what ``deploy/object-shapes.json`` holds). Exit 2 on an unknown task or a marker id used for
two objects.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--task", help="one task's objects only (default: every task)")
    parser.add_argument("--shapes", action="store_true", help="the objects' boxes, for the viewer, instead of the marker map")
    parser.add_argument("--out", type=Path, help="write here (default: print)")


def run(args: argparse.Namespace) -> int:
    from sim.errors import SimError

    try:
        if args.shapes:
            from sim.object_shapes import object_shapes_json

            text = object_shapes_json(args.task)
        else:
            from sim.marker_map import marker_map_json

            text = marker_map_json(args.task)
    except SimError as exc:
        print(f"lfd markers: {exc}", file=sys.stderr)
        return 2
    if args.out is None:
        sys.stdout.write(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}", file=sys.stderr)
    return 0
