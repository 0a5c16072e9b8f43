"""`lfd bench bus` runs end to end on a small load and reports zero loss (no speed asserted)."""

from __future__ import annotations

import json
import subprocess
import sys

from tools.local_bus import REPO_ROOT


def test_bench_bus_small_run_prints_one_json_document_with_zero_loss():
    result = subprocess.run(
        [sys.executable, "-m", "tools.cli", "bench", "bus", "--messages", "2000", "--pings", "50", "--rate", "4000"],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=150,
    )
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    assert doc["round_trip"]["samples"] == 50 and doc["round_trip"]["p50_ms"] > 0
    assert doc["round_trip_raw_zenoh"]["samples"] == 50 and doc["round_trip_raw_zenoh"]["payload_bytes"] == doc["round_trip"]["payload_bytes"]
    assert set(doc["round_trip_ratio_to_raw"]) == {"p50", "p99"} and doc["typed_layer_cpu"]["per_round_trip_us"] > 0
    for phase in ("recorder_paced", "publish_sustained_with_recorder"):
        assert doc[phase]["recorded"] == 2000 and doc[phase]["loss"] == 0 and doc[phase]["file_finished"]
    assert doc["replay_rate_0"]["received"] == 2000 and doc["replay_rate_0"]["in_order"]
    assert set(doc["targets"]) == {
        "round_trip_p50_le_0.3_ms",
        "round_trip_within_1.2x_raw_zenoh_p50_p99",
        "recorder_20k_zero_loss",
        "replay_20k_zero_loss",
    }
