"""The experiment harness never waits for ever: a replay whose simulator or executor was lost
fails the trial with the reason, a simulator that restarted (sim time went back) fails it too,
a stack that went quiet or lost a service for good stops the experiment with a clear error.
The test plays the stack's part on a real bus (router, planner status, presence)."""

from __future__ import annotations

import threading
import time

import pytest

from schemas import messages as m
from schemas import topics as T
from services.bus import BusConfig, Node
from services.teleop.client import TeleopClient
from tests.faults.helpers import wait_for
from tools.bench_load import sample_messages
from tools.experiments.harness import ExperimentError, Harness

STATE = sample_messages()[T.ROBOT_STATE.key]


class FakeStack(threading.Thread):
    """Publishes robot states (sim time from ``t0_ns``) until stopped; ``then`` runs once."""

    def __init__(self, node: Node, *, t0_ns: int = 10_000_000_000) -> None:
        super().__init__(daemon=True)
        self.node, self.t_ns, self.stop = node, t0_ns, threading.Event()
        self.pubs = {t.key: node.publisher(t) for t in (T.ROBOT_STATE, T.PLANNER_STATUS, T.PRESENCE)}

    def run(self) -> None:
        while not self.stop.is_set():
            self.pubs[T.ROBOT_STATE.key].publish(STATE(self.t_ns))
            self.t_ns += 10_000_000
            time.sleep(0.01)


@pytest.fixture()
def harness(router_endpoint):
    with TeleopClient(BusConfig(connect=[router_endpoint])) as client, Node("planner", BusConfig(connect=[router_endpoint])) as stack_node:
        h = Harness(client, quiet_s=3.0, recover_s=2.0)
        stack = FakeStack(stack_node)
        for pub in stack.pubs.values():
            assert pub.wait_for_subscribers(30)
        yield h, stack
        stack.stop.set()


def _timed(fn):
    t0 = time.monotonic()
    try:
        return fn(), time.monotonic() - t0
    except ExperimentError as exc:
        return exc, time.monotonic() - t0


def test_a_replay_whose_simulator_left_fails_the_trial_at_once(harness):
    h, stack = harness
    stack.start()

    def lose_it():
        time.sleep(1.0)
        stack.pubs[T.PRESENCE.key].publish(m.Presence(stamp_ns=0, service="simulator", instance="x", alive=False))
        stack.pubs[T.PLANNER_STATUS.key].publish(
            m.PlannerStatus(stamp_ns=stack.t_ns, state="failed", detail="the simulator left the bus mid-replay (simulator/x lost)")
        )
        stack.pubs[T.PRESENCE.key].publish(m.Presence(stamp_ns=0, service="simulator", instance="y", alive=True))

    threading.Thread(target=lose_it, daemon=True).start()
    (success, detail), took = _timed(lambda: h.replay("pick-place", timeout_s=100))
    assert success is False and "simulator left the bus" in detail and took < 10


def test_a_restarted_simulator_fails_the_trial(harness):
    h, stack = harness
    stack.start()
    threading.Timer(1.0, lambda: setattr(stack, "t_ns", 0)).start()  # a new simulator starts at 0
    (success, detail), took = _timed(lambda: h.replay("pick-place", timeout_s=100))
    assert success is False and "restarted mid-trial" in detail and took < 10


def test_a_quiet_stack_is_a_clear_error_not_a_hang(harness):
    h, _stack = harness  # nothing publishes
    error, took = _timed(lambda: h.replay("pick-place", timeout_s=100))
    assert isinstance(error, ExperimentError) and "nothing from the stack for 3 s" in str(error)
    assert took < 10


def test_a_service_gone_for_good_stops_the_experiment(harness):
    h, stack = harness
    stack.start()
    stack.pubs[T.PRESENCE.key].publish(m.Presence(stamp_ns=0, service="segmenter", instance="s", alive=False))
    wait_for(lambda: "segmenter" in h.lost, 10, "the harness hearing of the loss")
    error, took = _timed(lambda: h.replay("pick-place", timeout_s=100))
    assert isinstance(error, ExperimentError) and "the segmenter left the bus" in str(error) and "not back" in str(error)
    assert took < 10


PROBE = "probe: is the listener reached"


def _heard(h: Harness, events) -> None:
    """Block until the listener receives the client's events: a matched subscription can still
    lose a put sent at once on a loaded machine (seen: the replay_task event missing, the stop
    after it received), so probe events go out until one arrives (callers skip them)."""
    h.client.wait_for_consumers(30)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        h.client.event("resume", note=PROBE)
        item = events.get(0.5)
        if item is not None:
            events.done()
            return
    raise AssertionError("the client's events never reached the listener")


def _kinds(events, until: float, stop_at: str | None = None) -> list[str]:
    kinds: list[str] = []
    while time.monotonic() < until and (stop_at is None or stop_at not in kinds):
        item = events.get(0.5)
        if item is not None:
            events.done()
            if item[1].note != PROBE:
                kinds.append(item[1].kind)
    return kinds


def test_a_replay_past_its_timeout_is_stopped_so_it_cannot_run_into_the_next_trial(harness, router_endpoint):
    h, stack = harness
    with Node("executor", BusConfig(connect=[router_endpoint])) as listener:
        events = listener.inbox([T.TELEOP_EVENT])
        _heard(h, events)
        stack.start()
        (success, detail), took = _timed(lambda: h.replay("pick-place", timeout_s=0.5))
        assert success is False and detail.startswith("timed out after"), detail
        kinds = _kinds(events, time.monotonic() + 10, stop_at="stop")
        assert kinds[:1] == ["replay_task"] and "stop" in kinds, kinds
        # the executor refuses every skill while stopped: the next trial resumes it, once
        assert h.robot_stopped
        h.resume_if_stopped()
        h.resume_if_stopped()
        later = _kinds(events, time.monotonic() + 3)
        assert later == ["resume"] and not h.robot_stopped, later


def test_a_clock_a_tick_ahead_of_the_queued_states_is_not_a_restart(harness, router_endpoint):
    """The replay event is stamped with the client's clock, which can be a tick ahead of the
    robot states still queued for the harness (seen on a loaded machine: 'sim time went back
    from 128.06 s to 128.05 s'); only states going back among themselves mean a new simulator."""
    h, stack = harness
    clock = sample_messages()[T.CLOCK.key]
    with Node("simulator", BusConfig(connect=[router_endpoint])) as sim:
        ticks = sim.publisher(T.CLOCK)
        assert ticks.wait_for_subscribers(30)
        ticks.publish(clock(stack.t_ns + 50_000_000))  # the clock runs ahead of every state the stack sends
        wait_for(lambda: h.client.now_ns == stack.t_ns + 50_000_000, 10, "the client's clock")
        stack.start()
        (success, detail), _took = _timed(lambda: h.replay("pick-place", timeout_s=0.5))
    assert success is False and detail.startswith("timed out after"), detail
