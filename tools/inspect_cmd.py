"""`lfd inspect FILE...`: topics, counts, rates, time range and schemas of MCAP recordings.

Reads finished, unfinished (killed recorder) and damaged files, and says which. Several files
(a session's rotated parts) are summarised together. Exit code: 0 when nothing was lost,
1 when a file is damaged (what could be read is still printed) or cannot be read at all.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from datetime import datetime, timezone
from pathlib import Path

from services.recording import McapReadError, Recording, read_recording


@dataclass(frozen=True)
class TopicSummary:
    """One channel of a recording. Times are sim time (the messages' ``stamp_ns``)."""

    topic: str
    schema: str
    count: int
    first_stamp_ns: int | None
    last_stamp_ns: int | None

    @property
    def rate_hz(self) -> float | None:
        """Messages per second of sim time, ``None`` with fewer than two messages or no sim time span."""
        if self.count < 2 or self.first_stamp_ns is None or self.last_stamp_ns is None:
            return None
        span_ns = self.last_stamp_ns - self.first_stamp_ns
        return (self.count - 1) / (span_ns * 1e-9) if span_ns > 0 else None


def summarise(recording: Recording) -> list[TopicSummary]:
    """Per-channel counts and sim-time ranges, channels without messages included."""
    stats: dict[str, list[int]] = {}
    for msg in recording.messages:
        entry = stats.get(msg.topic)
        if entry is None:
            stats[msg.topic] = [1, msg.publish_time_ns, msg.publish_time_ns]
        else:
            entry[0] += 1
            entry[1] = min(entry[1], msg.publish_time_ns)
            entry[2] = max(entry[2], msg.publish_time_ns)
    out = []
    for topic in sorted(set(recording.channels) | set(stats)):
        count, first, last = stats.get(topic, (0, None, None))
        schema = recording.channels[topic].schema_name if topic in recording.channels else "?"
        out.append(TopicSummary(topic, schema, count, first, last))
    return out


def _iso(ns: int) -> str:
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).isoformat(timespec="milliseconds")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", type=Path, metavar="FILE", help="MCAP file(s) of one session")
    parser.add_argument("--all", action="store_true", help="also list channels without messages")
    parser.add_argument("--json", action="store_true", help="machine-readable output")


def run(args: argparse.Namespace) -> int:
    try:
        recording = read_recording(args.files)
    except McapReadError as exc:
        print(f"lfd inspect: error: {exc}", file=sys.stderr)
        return 1
    topics = [t for t in summarise(recording) if args.all or t.count]
    msgs = recording.messages
    stamps = [m.publish_time_ns for m in msgs]
    if args.json:
        doc = {
            "files": [
                {
                    "path": str(r.path),
                    "finished": r.finished,
                    "intact": r.intact,
                    "messages_read": r.messages_read,
                    "messages_expected": r.messages_expected,
                    "messages_lost": r.messages_lost,
                    "bytes_lost": r.bytes_lost,
                    "damage": r.damage,
                }
                for r in recording.reports
            ],
            "messages": len(msgs),
            "sim_time_ns": [min(stamps), max(stamps)] if stamps else None,
            "log_time_ns": [msgs[0].log_time_ns, msgs[-1].log_time_ns] if msgs else None,
            "topics": [{**asdict(t), "rate_hz": t.rate_hz} for t in topics],
        }
        print(json.dumps(doc, indent=2))
    else:
        for report in recording.reports:
            print(f"file:      {report.path}  ({report.size_bytes / 1e6:.2f} MB, {report.status_line()})")
        print(f"messages:  {len(msgs)}")
        if msgs:
            print(f"sim time:  {min(stamps) * 1e-9:.3f} s .. {max(stamps) * 1e-9:.3f} s  ({(max(stamps) - min(stamps)) * 1e-9:.3f} s)")
            wall_s = (msgs[-1].log_time_ns - msgs[0].log_time_ns) * 1e-9
            print(f"recorded:  {_iso(msgs[0].log_time_ns)} .. {_iso(msgs[-1].log_time_ns)}  ({wall_s:.3f} s wall)")
        width = max([len(t.topic) for t in topics] + [5])
        print(f"\n{'topic':<{width}}  {'count':>8}  {'rate Hz':>9}  {'sim time s':>23}  schema")
        for t in topics:
            rate = f"{t.rate_hz:9.2f}" if t.rate_hz is not None else f"{'-':>9}"
            span = (
                f"{t.first_stamp_ns * 1e-9:10.3f} .. {t.last_stamp_ns * 1e-9:9.3f}"
                if t.first_stamp_ns is not None and t.last_stamp_ns is not None
                else f"{'-':>23}"
            )
            print(f"{t.topic:<{width}}  {t.count:>8}  {rate}  {span}  {t.schema}")
    damaged = [r for r in recording.reports if not r.intact]
    for report in recording.reports:
        if not report.finished and report.intact:
            print(f"lfd inspect: note: {report.path} is unfinished (recorder killed?); every chunk in it was read", file=sys.stderr)
        for note in report.notes if report.intact else ():
            print(f"lfd inspect: note: {note}", file=sys.stderr)
    for report in damaged:
        print("lfd inspect: error: damaged file, every readable message was salvaged:", file=sys.stderr)
        for line in report.lines():
            print(f"  {line}", file=sys.stderr)
    return 1 if damaged else 0
