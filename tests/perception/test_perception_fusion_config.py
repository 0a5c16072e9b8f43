"""Several markers per object, fused robustly; the marker map and its loaders."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.transforms import make_transform, rotation_angle_rad
from services.perception.config import (
    FusionConfig,
    PerceptionConfig,
    load_config,
    parse_marker_map,
)
from services.perception.errors import PerceptionConfigError
from services.perception.fuse import _Vote, fuse_votes


def _pose(position, yaw_deg=0.0):
    return make_transform(Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix(), np.asarray(position, float))


def test_perception_fusion_rejects_the_disagreeing_marker() -> None:
    votes = [
        _Vote(1, _pose([0.5, 0.1, 0.0], 10.0), 0.9),
        _Vote(2, _pose([0.502, 0.1, 0.0], 11.0), 0.8),
        _Vote(3, _pose([0.5, 0.099, 0.001], 9.5), 0.7),
        _Vote(4, _pose([0.56, 0.1, 0.0], 60.0), 0.95),  # a misread or flipped marker
    ]
    fused = fuse_votes("board", votes, FusionConfig())
    assert fused.marker_ids == (1, 2, 3) and fused.rejected_ids == (4,)
    assert np.linalg.norm(fused.torso_from_object[:3, 3] - [0.5007, 0.0997, 0.0003]) < 0.001
    assert np.degrees(rotation_angle_rad(fused.torso_from_object, _pose([0, 0, 0], 10.2))) < 0.6
    assert 0.0 < fused.quality <= 1.0


def test_perception_fusion_weights_the_inliers_by_quality() -> None:
    """Two agreeing markers (within the gates) of very different quality: the fused pose lies
    near the good one (weighted mean 1.5 mm, 0.8 deg from it), not half way (plain mean 7.5 mm, 4 deg)."""
    good = _Vote(1, _pose([0.500, 0.1, 0.0], 0.0), 0.9)
    poor = _Vote(2, _pose([0.515, 0.1, 0.0], 8.0), 0.1)
    fused = fuse_votes("board", [good, poor], FusionConfig())
    assert fused.marker_ids == (1, 2) and fused.rejected_ids == ()
    np.testing.assert_allclose(fused.torso_from_object[:3, 3], [0.9 * 0.500 + 0.1 * 0.515, 0.1, 0.0], atol=1e-4)
    yaw_deg = np.degrees(Rotation.from_matrix(fused.torso_from_object[:3, :3]).as_euler("xyz")[2])
    assert abs(yaw_deg - 0.8) < 0.1, yaw_deg
    # the same votes, equally good: half way
    equal = fuse_votes("board", [_Vote(1, good.torso_from_object, 0.5), _Vote(2, poor.torso_from_object, 0.5)], FusionConfig())
    np.testing.assert_allclose(equal.torso_from_object[:3, 3], [0.5075, 0.1, 0.0], atol=1e-4)


def test_perception_fusion_medoid_is_quality_weighted() -> None:
    """One good marker against two poor ones that agree with each other 3 cm away: the
    quality-weighted medoid is the good marker, so the poor pair is rejected (an unweighted
    medoid would pick the pair and reject the good one)."""
    votes = [
        _Vote(1, _pose([0.50, 0.1, 0.0]), 0.95),
        _Vote(2, _pose([0.53, 0.1, 0.0]), 0.1),
        _Vote(3, _pose([0.53, 0.1, 0.0]), 0.1),
    ]
    fused = fuse_votes("board", votes, FusionConfig())
    assert fused.marker_ids == (1,) and fused.rejected_ids == (2, 3)
    np.testing.assert_allclose(fused.torso_from_object[:3, 3], [0.50, 0.1, 0.0], atol=1e-9)


def test_perception_fusion_of_one_marker_is_that_marker() -> None:
    vote = _Vote(5, _pose([0.4, 0.0, 0.1], 30.0), 0.6)
    fused = fuse_votes("cup", [vote], FusionConfig())
    assert fused.marker_ids == (5,) and fused.quality == 0.6
    np.testing.assert_array_equal(fused.torso_from_object, vote.torso_from_object)


def test_perception_marker_map_rejects_duplicates_and_foreign_ids() -> None:
    with pytest.raises(ValueError, match="both"):
        PerceptionConfig(marker_map=parse_marker_map({"a": [{"id": 1, "side_m": 0.05}], "b": [{"id": 1, "side_m": 0.05}]}))
    with pytest.raises(ValueError, match="DICT_4X4_50"):
        PerceptionConfig(marker_map=parse_marker_map({"a": [{"id": 50, "side_m": 0.05}]}))
    with pytest.raises(PerceptionConfigError):
        parse_marker_map({"a": [{"id": 1, "side_m": -0.05}]})
    with pytest.raises(PerceptionConfigError):
        parse_marker_map({"a": [{"id": 1, "side_m": 0.05, "object_from_marker": [1, 2, 3]}]})


def test_perception_load_config_reads_files_and_reports_errors(tmp_path) -> None:
    good = tmp_path / "perception.json"
    good.write_text(json.dumps({"marker_map": {"cup": [{"id": 7, "side_m": 0.04}]}, "tracker": {"window": 7}}))
    cfg = load_config(good)
    assert cfg.tracker.window == 7 and cfg.marker_owner()[7][0] == "cup"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"tracker": {"window": 0}}))
    with pytest.raises(PerceptionConfigError, match="tracker.window"):
        load_config(bad)
    with pytest.raises(PerceptionConfigError, match="cannot read"):
        load_config(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(PerceptionConfigError, match="cannot parse"):
        load_config(tmp_path / "broken.json")


def test_perception_service_takes_the_marker_map_from_its_flag_or_config(tmp_path, caplog) -> None:
    import argparse
    import importlib

    main_module = importlib.import_module("services.perception.__main__")
    marker_file = tmp_path / "markers.json"
    marker_file.write_text(json.dumps({"cup": [{"id": 7, "side_m": 0.04}]}))
    config_file = tmp_path / "perception.json"
    config_file.write_text(json.dumps({"marker_map": {"box": [{"id": 2, "side_m": 0.05}]}}))

    def args(**kw):
        base = {"config": None, "marker_map": None, "connect": ["tcp/127.0.0.1:7999"], "session": None}
        return argparse.Namespace(**{**base, **kw})

    assert list(main_module.config_from_args(args(marker_map=marker_file)).marker_map) == ["cup"]
    assert list(main_module.config_from_args(args(config=config_file)).marker_map) == ["box"]
    assert list(main_module.config_from_args(args(config=config_file, marker_map=marker_file)).marker_map) == ["cup"]
    with caplog.at_level("WARNING"):
        bare = main_module.config_from_args(args())
    assert bare.marker_map == {} and bare.bus.connect == ["tcp/127.0.0.1:7999"]
    assert "no marker map" in caplog.text
    (tmp_path / "broken.json").write_text("[1, 2]")
    with pytest.raises(PerceptionConfigError, match="must map object names"):
        main_module.config_from_args(args(marker_map=tmp_path / "broken.json"))
