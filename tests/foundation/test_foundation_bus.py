"""Two Zenoh sessions in one process, through a private router on loopback."""


import pytest

from schemas import topics as T
from schemas.messages import TeleopEvent
from services.bus import BusConfig, Node, RouterUnreachableError, live_processes, query_stats
from tools.local_bus import free_loopback_port as free_port


@pytest.fixture()
def cfg(router_endpoint):
    return BusConfig(connect=[router_endpoint])


def test_typed_pubsub_in_order_with_seq(cfg):
    with Node("teleop", cfg) as a, Node("segmenter", cfg) as b:
        inbox = b.inbox([T.TELEOP_EVENT])
        pub = a.publisher(T.TELEOP_EVENT)
        assert pub.wait_for_subscribers(5.0)
        for i in range(500):
            pub.publish(TeleopEvent(stamp_ns=i, kind="stop", note=str(i)))
        got = []
        while len(got) < 500:
            item = inbox.get(5.0)
            assert item is not None, f"only {len(got)} arrived"
            got.append(item[1])
            inbox.done()
        assert [g.seq for g in got] == list(range(500))
        assert [g.note for g in got] == [str(i) for i in range(500)]
        stats = query_stats(a.session, "segmenter")
        assert stats and stats[0]["processed"] == 500


def test_inbox_keeps_order_across_keys(cfg):
    from schemas.messages import SegmentRequest

    with Node("planner", cfg) as a, Node("segmenter", cfg) as b:
        inbox = b.inbox([T.TELEOP_EVENT, T.SEGMENT_REQUEST])
        p1, p2 = a.publisher(T.TELEOP_EVENT), a.publisher(T.SEGMENT_REQUEST)
        assert p1.wait_for_subscribers(5.0) and p2.wait_for_subscribers(5.0)
        for i in range(200):
            if i % 3:
                p1.publish(TeleopEvent(stamp_ns=i, kind="stop"))
            else:
                p2.publish(SegmentRequest(stamp_ns=i, request_id=str(i)))
        stamps = []
        while len(stamps) < 200:
            item = inbox.get(5.0)
            assert item is not None
            stamps.append(item[1].stamp_ns)
        assert stamps == list(range(200))


def test_malformed_payloads_are_counted_and_dropped(cfg):
    with Node("teleop", cfg) as a, Node("segmenter", cfg) as b:
        inbox = b.inbox([T.TELEOP_EVENT])
        pub = a.publisher(T.TELEOP_EVENT)
        assert pub.wait_for_subscribers(5.0)
        for bad in (b"not json", b'{"stamp_ns": 1}', b'{"stamp_ns": 1, "kind": "dance"}'):
            pub.put_raw(bad)
        pub.publish(TeleopEvent(stamp_ns=7, kind="stop"))
        item = inbox.get(5.0)
        assert item is not None and item[1].stamp_ns == 7
        assert b.invalid.counts[T.TELEOP_EVENT.key] == 3


def test_publisher_rejects_the_wrong_model(cfg):
    from schemas.messages import SegmentRequest

    with Node("teleop", cfg) as a:
        pub = a.publisher(T.TELEOP_EVENT)
        with pytest.raises(TypeError, match="carries TeleopEvent"):
            pub.publish(SegmentRequest(stamp_ns=0, request_id="x"))


def test_liveliness_lists_processes(cfg):
    with Node("perception", cfg, instance="p1"), Node("status", cfg) as probe:
        assert ("perception", "p1") in live_processes(probe.session)
    with Node("status", cfg) as probe:
        assert ("perception", "p1") not in live_processes(probe.session)


def test_unreachable_router_is_one_clear_line():
    cfg = BusConfig(connect=[f"tcp/127.0.0.1:{free_port()}"], connect_timeout_ms=500)
    with pytest.raises(RouterUnreachableError) as err:
        Node("teleop", cfg)
    assert "\n" not in str(err.value) and "cannot reach the Zenoh router" in str(err.value)


def test_router_port_in_use_is_one_clear_line(router_endpoint):
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "services.router", "--listen", router_endpoint], capture_output=True, text=True, timeout=30
    )
    assert out.returncode == 1
    assert "address already in use" in out.stderr
    assert "Traceback" not in out.stderr


def test_every_instance_of_a_service_answers_stats(cfg):
    """Replies on one key are consolidated into one: each instance replies on its own key."""
    with Node("perception", cfg, instance="p1"), Node("perception", cfg, instance="p2"), Node("status", cfg) as probe:
        stats = query_stats(probe.session, "perception")
        assert sorted(s["instance"] for s in stats) == ["p1", "p2"]
        assert all(s["oversized"] == {} and s["unmatched_puts"] == {} for s in stats)


def test_oversized_payloads_are_refused_unread_and_counted(cfg):
    limit = T.TELEOP_EVENT.max_payload_bytes
    with Node("teleop", cfg) as a, Node("segmenter", cfg) as b:
        inbox = b.inbox([T.TELEOP_EVENT])
        pub = a.publisher(T.TELEOP_EVENT)
        assert pub.wait_for_subscribers(5.0)
        huge = TeleopEvent(stamp_ns=1, kind="stop", note="x" * (limit + 1))
        pub.publish(huge)  # valid, but larger than the topic allows
        pub.publish(TeleopEvent(stamp_ns=2, kind="stop"))
        item = inbox.get(5.0)
        assert item is not None and item[1].stamp_ns == 2
        assert b.invalid.oversized[T.TELEOP_EVENT.key] == 1 and b.invalid.counts[T.TELEOP_EVENT.key] == 0
        (stats,) = query_stats(a.session, "segmenter")
        assert stats["oversized"] == {T.TELEOP_EVENT.key: 1}
