"""The planner: performs the learned task, sequenced by Algorithm 1 (paper 3.2.4) or the learned FSA (paper 4.2).

One thread takes the inbox in bus order (demonstrations, segmentations, object poses, robot
state, teleop events, executor status); :class:`services.planner.replay.PlannerCore` decides,
so the outputs (task FSA, decisions, skill requests, planner status) are a function of the
ordered inputs. ``--default-method`` sets how a replay_task without a method is sequenced, ``--classifier-frame``
the frame of the FSA's transition classifiers, ``--held-aim`` whether a carried object is aimed rather than the tool.
"""

from __future__ import annotations

import argparse
import logging
import os
import typing

from schemas import messages as m
from schemas import topics as T
from schemas.messages import SequencingMethod
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.journal import Journal
from services.bus.serve import serve
from services.bus.signals import stop_on_signals
from services.planner.acks import with_acks
from services.planner.config import FsaConfig, PlannerConfig, ReplayConfig
from services.planner.fsa.observation import ClassifierFrame, FeatureConfig
from services.planner.grip import HeldAimConfig
from services.planner.replay import PlannerCore

log = logging.getLogger("planner")


def lost_replay(journal: Journal) -> list[tuple[T.Topic, m.Message]]:
    """A planner restarted mid-replay (its journal names the replay) reports it failed: the
    executor may have finished the skill, nobody will send the next one."""
    doc = journal.load()
    if not doc.get("fsa_id"):
        return []
    detail = f"replay {doc['fsa_id']} lost: the planner restarted mid-replay (restart {os.environ.get('LFD_RESTARTS', '?')})"
    log.warning(detail)
    journal.save({})
    return [(T.PLANNER_STATUS, m.PlannerStatus(stamp_ns=int(doc.get("stamp_ns", 0)), state="failed", fsa_id=doc["fsa_id"], detail=detail))]


def main(cfg: PlannerConfig) -> None:
    stop = stop_on_signals()
    core = PlannerCore(cfg.replay)
    journal = Journal("planner")
    kept: list[str | None] = [None]

    def after_each() -> None:  # the replay in flight, so that a restart can report it lost
        fsa_id = core.run.fsa_id if core.run is not None else None
        if fsa_id != kept[0]:
            journal.save({"fsa_id": fsa_id, "stamp_ns": core.now_ns} if fsa_id else {})
            kept[0] = fsa_id

    serve(
        "planner",
        cfg.bus,
        with_acks(core),
        stop=stop,
        on_start=lambda: lost_replay(journal),
        after_each=after_each if journal.enabled else None,
    )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.planner", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--default-method", choices=typing.get_args(SequencingMethod), default=ReplayConfig().default_method,
        help="sequencing of a replay_task event that names no method (default %(default)s)",
    )
    parser.add_argument(
        "--classifier-frame", choices=typing.get_args(ClassifierFrame),
        default=os.environ.get("LFD_PLANNER_CLASSIFIER_FRAME") or FeatureConfig().classifier_frame,
        help="the frame the FSA's transition classifiers see the observation in (default %(default)s; env LFD_PLANNER_CLASSIFIER_FRAME)",
    )  # fmt: skip
    parser.add_argument(
        "--held-aim", action=argparse.BooleanOptionalAction, default=os.environ.get("LFD_PLANNER_HELD_AIM", "0") == "1",
        help="move the tool so a carried object, as perception sees it in the hand, follows the demonstration "
             "(docs/algorithms.md 8.12; default off; env LFD_PLANNER_HELD_AIM=1)",
    )  # fmt: skip
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    fsa = FsaConfig(features=FeatureConfig(classifier_frame=args.classifier_frame))
    replay = ReplayConfig(default_method=args.default_method, fsa=fsa, held_aim=HeldAimConfig(enabled=args.held_aim))
    log.info("planner settings: default method %s, classifier frame %s, held-object aim %s", args.default_method, args.classifier_frame,
             "on" if args.held_aim else "off")  # fmt: skip
    try:
        main(PlannerConfig(bus=bus_config_from_args(args), replay=replay))
    except BusError as exc:
        raise SystemExit(f"planner: {exc}") from None
