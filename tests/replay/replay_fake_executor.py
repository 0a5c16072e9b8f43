"""A tiny deterministic stand-in for the executor, to test `lfd replay --compare`.

Once subscribed it publishes one ExecutorStatus "ready" (tests wait for it before sending).
For every input it takes from its inbox it publishes one ExecutorStatus naming the input, and
one LogLine (a topic the executor shares with other producers, so the comparison skips it).
``--perturb-at I`` changes the I-th status: the "deliberately different output".
Run it by path: ``python tests/replay/replay_fake_executor.py --connect ENDPOINT``.
"""

from __future__ import annotations

import argparse

from schemas import topics as T
from schemas.messages import ExecutorStatus, LogLine
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.node import Node
from services.bus.signals import stop_on_signals


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--perturb-at", type=int, default=-1)
    add_bus_args(parser)
    args = parser.parse_args()
    setup_logging(args)
    stop = stop_on_signals()
    with Node("executor", bus_config_from_args(args)) as node:
        status = node.publisher(T.EXECUTOR_STATUS)
        logs = node.publisher(T.LOG)
        inbox = node.inbox(T.consumed_by("executor"))
        status.wait_for_subscribers(10.0)  # a put before anyone matches is lost
        status.publish(ExecutorStatus(stamp_ns=0, state="idle", detail="ready"))
        for index, (topic, msg) in enumerate(inbox.messages(stop)):
            detail = f"{topic.key}#{msg.seq}" + (" perturbed" if index == args.perturb_at else "")
            status.publish(ExecutorStatus(stamp_ns=msg.stamp_ns, state="idle", detail=detail, progress=(index % 10) / 10))
            logs.publish(LogLine(stamp_ns=msg.stamp_ns, service="executor", level="INFO", logger="fake", message=detail))


if __name__ == "__main__":
    main()
