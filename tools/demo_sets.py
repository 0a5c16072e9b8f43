"""Demonstration sets: one session of a task's teacher demonstrations, recorded once through the
stack and kept as a small JSON file, so segmentations can be compared without the simulator.

A set is what the segmenter assembled from one session (its published
:class:`~schemas.messages.Demonstration` messages: 10 Hz tool poses, gripper, active arm and the
object poses perception saw) plus the teacher's phases (:mod:`tools.skill_recognition`), nothing
else: a pick-place set is about 0.3 MB. Session ``k`` of a task demonstrates the task's
demonstration configurations (:data:`DEMO_CONFIG_SETS`) with teacher seeds ``100 k + i`` for the
``i``-th demonstration, as ``lfd experiment <task> --seed k`` does.

    sets = ensure_sets([("pick-place", 0), ("pick-place", 1)], data_dir)  # records the missing ones
    demos, phases = sets[0].demonstrations, sets[0].phases

Recording starts a private stack (simulator in lockstep, perception, executor, segmenter) on its
own router, as an experiment does, and takes it down afterwards.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from schemas import messages as m
from tools.launcher import REPO_ROOT
from tools.skill_recognition import Phase, phases_from_json, phases_to_json

log = logging.getLogger(__name__)

SET_VERSION = 1
#: task -> the configuration set of the task (``Task.configuration_sets``) a session demonstrates
DEMO_CONFIG_SETS: dict[str, str] = {
    "pick-place": "demo",
    "whiteboard": "paper-demos",
    "assembly": "demo",
    "peg-in-hole": "demo",
}
DEFAULT_DATA_DIR = REPO_ROOT / "logs" / "demo-sets"
#: services a recording needs (the router comes with them)
RECORDING_STACK = ["simulator", "perception", "executor", "segmenter"]


class DemoSetError(RuntimeError):
    """A set cannot be read or recorded; the message says why."""


@dataclass(frozen=True)
class DemoSet:
    """One recorded session: ``configs[i]`` was demonstrated as ``demonstrations[i]`` (teacher
    seed ``teacher_seeds[i]``); ``phases`` by demo_id."""

    task: str
    session: int
    configs: tuple[str, ...]
    teacher_seeds: tuple[int, ...]
    demonstrations: tuple[m.Demonstration, ...]
    phases: dict[str, list[Phase]]

    def to_json(self) -> dict:
        return {
            "version": SET_VERSION,
            "task": self.task,
            "session": self.session,
            "configs": list(self.configs),
            "teacher_seeds": list(self.teacher_seeds),
            "phases": phases_to_json(self.phases),
            "demonstrations": [d.model_dump(mode="json") for d in self.demonstrations],
        }

    @classmethod
    def from_json(cls, doc: dict) -> "DemoSet":
        try:
            if int(doc["version"]) != SET_VERSION:
                raise DemoSetError(f"demonstration set version {doc['version']}, this code reads {SET_VERSION}")
            return cls(
                task=str(doc["task"]),
                session=int(doc["session"]),
                configs=tuple(str(c) for c in doc["configs"]),
                teacher_seeds=tuple(int(s) for s in doc["teacher_seeds"]),
                demonstrations=tuple(m.Demonstration.model_validate(d) for d in doc["demonstrations"]),
                phases=phases_from_json(doc["phases"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DemoSetError(f"malformed demonstration set: {exc}") from None

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.to_json(), separators=(",", ":")))
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path) -> "DemoSet":
        try:
            return cls.from_json(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise DemoSetError(f"{path}: cannot read the demonstration set ({exc})") from None


def set_path(data_dir: Path, task: str, session: int) -> Path:
    return Path(data_dir) / f"{task}-session{session}.json"


def session_configs(task: str) -> list[str]:
    """The configurations one session demonstrates, in order."""
    from sim.tasks import make_task

    if task not in DEMO_CONFIG_SETS:
        raise DemoSetError(f"no demonstration set is defined for task {task!r} (known: {', '.join(DEMO_CONFIG_SETS)})")
    return list(make_task(task).configuration_sets()[DEMO_CONFIG_SETS[task]])


def teacher_seed(session: int) -> int:
    """Teacher seed of a session's first demonstration (the i-th uses this + i)."""
    return 100 * int(session)


def ensure_sets(wanted: Iterable[tuple[str, int]], data_dir: Path = DEFAULT_DATA_DIR, *,
                record: bool = True) -> list[DemoSet]:
    """The sets asked for, in order: read from ``data_dir``, the missing ones recorded (one stack
    for all of them) unless ``record`` is False (then :class:`DemoSetError`)."""
    wanted = list(wanted)
    missing = [(t, s) for t, s in wanted if not set_path(data_dir, t, s).exists()]
    if missing:
        if not record:
            raise DemoSetError("not recorded: " + ", ".join(f"{t} session {s}" for t, s in missing))
        record_sets(missing, data_dir)
    return [DemoSet.load(set_path(data_dir, t, s)) for t, s in wanted]


def record_sets(wanted: list[tuple[str, int]], data_dir: Path, *, assembly_timeout_s: float = 120.0) -> None:
    """Record every (task, session) of ``wanted`` on one private stack; each set is saved as soon as
    it is complete. Raises :class:`DemoSetError` when a teacher fails or the stack does not come up."""
    from services.bus.config import BusConfig
    from services.teleop.client import TeleopClient
    from tools import launcher_cmd
    from tools.experiments.harness import Harness
    from tools.local_bus import free_loopback_port

    logs = Path(data_dir) / "stack-logs"
    logs.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    session_id = f"demo-sets-{time.strftime('%Y%m%d-%H%M%S')}"
    os.environ.setdefault("LFD_SIM_MODE", "lockstep")
    up = argparse.Namespace(services=RECORDING_STACK, router=endpoint, session=session_id, timeout=180.0, logs=logs)
    if launcher_cmd.up(up) != 0:
        raise DemoSetError(f"the recording stack did not come up (logs in {logs})")
    try:
        with TeleopClient(BusConfig(connect=[endpoint], session_id=session_id)) as client:
            harness = Harness(client)
            for task, session in wanted:
                configs = session_configs(task)
                print(f"recording {task} session {session}: {len(configs)} demonstrations", file=sys.stderr)
                result: dict = {}
                try:
                    phases = harness.demonstrate(task, configs, teacher_seed=teacher_seed(session), result=result)
                except Exception as exc:  # ExperimentError, bus errors: the set is not usable
                    raise DemoSetError(f"{task} session {session}: {exc}") from exc
                ids = [d["demo_id"] for d in result["demonstrations"]]
                deadline = time.monotonic() + assembly_timeout_s
                while True:
                    assembled = harness.assembled_demonstrations()
                    if all(i in assembled for i in ids):
                        break
                    if time.monotonic() > deadline:
                        raise DemoSetError(f"{task} session {session}: the segmenter did not publish "
                                           f"{[i for i in ids if i not in assembled]}")
                    time.sleep(0.5)
                demo_set = DemoSet(
                    task=task, session=session, configs=tuple(configs),
                    teacher_seeds=tuple(teacher_seed(session) + i for i in range(len(configs))),
                    demonstrations=tuple(assembled[i] for i in ids), phases=phases,
                )
                demo_set.save(set_path(data_dir, task, session))
                print(f"saved {set_path(data_dir, task, session)}", file=sys.stderr)
    finally:
        launcher_cmd.down(argparse.Namespace(services=[], logs=logs))
