"""`lfd bench perception` on the synthetic source: one JSON document with the fields promised."""

from __future__ import annotations

import argparse
import json

from tools import bench_perception


def test_perception_bench_synthetic_smoke(capsys) -> None:
    parser = argparse.ArgumentParser()
    bench_perception.register(parser)
    assert bench_perception.run(parser.parse_args(["--source", "synthetic", "--frames", "2"])) == 0
    report = json.loads(capsys.readouterr().out)
    synthetic = report["synthetic"]
    assert synthetic["frames"] == 8 and synthetic["markers_in_view"] > 0
    assert 0.5 <= synthetic["detection_rate"] <= 1.0
    assert synthetic["position_error_mm"]["median"] < 5.0
    assert synthetic["orientation_error_deg"]["median"] < 2.0
    assert synthetic["ms_per_image"]["cpu"]["median"] > 0.0
    assert set(synthetic["groups"]) == {"near-table", "far-small", "jpeg-noisy", "board"}


def test_perception_bench_rejects_bad_arguments(capsys) -> None:
    parser = argparse.ArgumentParser()
    bench_perception.register(parser)
    assert bench_perception.run(parser.parse_args(["--source", "synthetic", "--frames", "0"])) == 2
    assert "--frames" in capsys.readouterr().err
