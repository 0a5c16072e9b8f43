"""The router is killed (SIGKILL) and started again on its port mid-stream: the recorder and the
publisher reconnect by themselves, the recording marks the gap, and every message published
while a subscriber matched is in the recording (but the last ones put before the kill, which
the dying router may still have held: at most ``IN_FLIGHT_S``)."""

from __future__ import annotations

import json
import signal
import time

from schemas import topics as T
from services.bus import live_processes
from services.recording import read_recording
from tests.faults.helpers import Router, Streamer, start_recorder, streaming_node, wait_for

#: messages put this shortly before the kill may die with the router (its socket buffers)
IN_FLIGHT_S = 0.2
DOWN_S = 1.5


def test_router_killed_and_restarted_everyone_reconnects_and_the_gap_is_marked(tmp_path):
    router = Router()
    router.start()
    recorder = start_recorder(router.endpoint, tmp_path, "gap")
    node, pub = streaming_node(router.endpoint)
    streamer = Streamer(pub, rate_hz=200.0)
    try:
        assert pub.wait_for_subscribers(60), "the recorder never subscribed"
        streamer.start()
        wait_for(lambda: len(streamer.puts) >= 200, 30, "a second of stream before the kill")
        kill_ns = time.monotonic_ns()
        router.kill()
        wait_for(lambda: not pub.matching, 10, "the publisher noticing its router is gone")
        time.sleep(DOWN_S)
        restart_ns = time.monotonic_ns()
        router.start()
        reachable_ns = time.monotonic_ns()
        wait_for(lambda: pub.matching, 30, "the publisher and the recorder reconnecting by themselves")
        back_ns = time.monotonic_ns()
        n_back = len(streamer.puts)
        wait_for(lambda: len(streamer.puts) >= n_back + 200, 30, "a second of stream after the restart")
        streamer.stop.set()
        streamer.join(10)
        assert node.flush(10.0)
        assert "recorder" in {s for s, _ in live_processes(node.session)}, "the recorder is not back on the new router"
    finally:
        streamer.stop.set()
        if streamer.is_alive():
            streamer.join(10)
        node.close()
        recorder.send_signal(signal.SIGINT)
        code = recorder.wait(60)
        router.stop()
    assert code == 0, recorder.stderr.read().decode() if recorder.stderr else code

    rec = read_recording(sorted(tmp_path.glob("gap*.mcap")))
    assert all(r.finished and r.intact for r in rec.reports)
    events = [json.loads(m.data) for m in rec.messages if m.topic == T.TELEOP_EVENT.key]
    recorded = {e["stamp_ns"] for e in events}
    gaps = [(i, json.loads(m.data)) for i, m in enumerate(rec.messages) if m.topic == T.RECORDING_GAP.key]
    kinds = [g["kind"] for _, g in gaps]
    assert kinds == ["router_lost", "router_back"], kinds
    # the gap marks sit where the stream has its hole
    order = [m.topic for m in rec.messages]
    lost_at, back_at = gaps[0][0], gaps[1][0]
    before = [json.loads(m.data)["stamp_ns"] for m in rec.messages[:lost_at] if m.topic == T.TELEOP_EVENT.key]
    after = [json.loads(m.data)["stamp_ns"] for m in rec.messages[back_at:] if m.topic == T.TELEOP_EVENT.key]
    assert before and after and max(before) < min(after) and len(before) + len(after) == len(events), order[:0]

    owed = [p.index for p in streamer.puts if p.matched and not (kill_ns - IN_FLIGHT_S * 1e9 <= p.at_ns <= back_ns)]
    missing = sorted(set(owed) - recorded)
    assert not missing, f"{len(missing)} of {len(owed)} messages put while matched are not recorded: {missing[:10]}"
    in_flight_lost = [p.index for p in streamer.puts if p.matched and p.index not in recorded]
    unmatched = sum(not p.matched for p in streamer.puts)
    assert unmatched > 0 and pub.unmatched_puts >= unmatched  # the hole was counted by the publisher
    print(
        f"router down {(restart_ns - kill_ns) * 1e-9:.2f} s, up again after {(reachable_ns - restart_ns) * 1e-9:.2f} s, "
        f"publisher and recorder reconnected {(back_ns - reachable_ns) * 1e-9:.2f} s later; "
        f"{unmatched} puts unmatched (dropped, counted), {len(in_flight_lost)} matched puts lost in flight at the kill"
    )
