"""Typed configuration of the perception service.

Every length is in metres, every angle in degrees (named ``*_deg``), every time in seconds
(``*_s``). The marker map says which object carries which ArUco markers and where; it comes
from the config file or a marker-map file (``--marker-map``; for the simulated tasks
``deploy/marker-map.json``, written by ``lfd markers``), never from the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from schemas.geometry import Pose
from services.bus.config import BusConfig
from services.perception.errors import PerceptionConfigError

ArucoDictionaryName = Literal[
    "DICT_4X4_50",
    "DICT_4X4_100",
    "DICT_4X4_250",
    "DICT_4X4_1000",
    "DICT_5X5_50",
    "DICT_5X5_100",
    "DICT_5X5_250",
    "DICT_5X5_1000",
    "DICT_6X6_50",
    "DICT_6X6_100",
    "DICT_6X6_250",
    "DICT_6X6_1000",
    "DICT_7X7_50",
    "DICT_7X7_100",
    "DICT_7X7_250",
    "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL",
    "DICT_APRILTAG_16h5",
    "DICT_APRILTAG_25h9",
    "DICT_APRILTAG_36h10",
    "DICT_APRILTAG_36h11",
]


class _Config(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class MarkerSpec(_Config):
    """One printed ArUco marker on an object.

    The marker frame is OpenCV's: origin at the centre of the black square, x to the right and
    y up as the marker is printed, z out of the face (towards a camera that sees it).
    """

    id: int = Field(ge=0, description="ArUco id in the configured dictionary")
    side_m: float = Field(gt=0.0, le=1.0, description="edge of the black square (not the white margin), metres")
    object_from_marker: Pose = Field(default_factory=Pose, description="the marker frame in the object's frame")


#: object name -> the markers it carries
MarkerMap = dict[str, list[MarkerSpec]]


class DetectorConfig(_Config):
    """ArUco detection (OpenCV's ``cv2.aruco.ArucoDetector``)."""

    dictionary: ArucoDictionaryName = Field(
        default="DICT_4X4_50", description="printed marker family; 4x4 bits keep cells large on small markers"
    )
    corner_refinement: Literal["edges", "none", "subpix", "contour", "apriltag"] = Field(
        default="edges",
        description="sub-pixel corners (PnP accuracy depends on them): 'edges' fits lines to the four outer edges "
        "(detect.refine_corners_by_edges); the others are OpenCV's. On 25-50 px markers OpenCV's 'subpix' measured "
        "0.42 px mean corner error, biased 0.3 px inwards (markers look farther); 'apriltag' 0.14 px but 80 ms a frame",
    )
    min_marker_perimeter_rate: float = Field(
        default=0.02,
        gt=0.0,
        lt=1.0,
        description="smallest marker perimeter as a fraction of the image's larger side (0.02 * 640 = 13 px)",
    )
    upsample: int = Field(
        default=2,
        ge=1,
        le=4,
        description="search markers in the image enlarged this many times: on SAPIEN renders of the tasks, 2 found "
        "24 of 24 markers (3 cm cubes' faces at 0.7 m, 18-30 px, up to 65 deg oblique), 1 found 20 (23 with "
        "error_correction_rate 1) and costs a third of the time",
    )
    bits_pixels_per_cell: int = Field(default=8, ge=2, description="resolution at which a candidate's bits are read")
    bits_ignored_margin_per_cell: float = Field(
        default=0.3, ge=0.0, lt=0.5, description="margin of each cell ignored when reading its bit (small markers blur into neighbours)"
    )
    threshold_window_min_px: int = Field(default=5, ge=3, description="smallest adaptive-threshold window (search image pixels)")
    threshold_window_max_px: int = Field(default=29, ge=3, description="largest adaptive-threshold window")
    threshold_window_step_px: int = Field(default=4, ge=1, description="step between adaptive-threshold windows")
    error_correction_rate: float = Field(
        default=1.0,
        ge=0.0,
        le=1.0,
        description="fraction of the dictionary's correctable bit errors to correct (OpenCV's default 0.6 corrects "
        "none in DICT_4X4_50; 1.0 corrects one and found 68 % instead of 40 % of 3 cm markers at 0.8-1.2 m)",
    )
    image_gamma: float = Field(
        default=2.2,
        gt=0.0,
        description="encoding gamma of the colour image (sRGB ~2.2; 1 = linear): edges are located in linear light. "
        "Measured on SAPIEN renders: with 1, markers came out 3 % small and PnP 20 mm too far",
    )
    max_reprojection_error_px: float = Field(
        default=2.0, gt=0.0, description="PnP solutions worse than this (RMS over the 4 corners) are discarded"
    )
    opencv_threads: int = Field(
        default=1, ge=0, description="cv2.setNumThreads; 1 keeps the service to one core (0: OpenCV's default)"
    )

    @model_validator(mode="after")
    def _windows(self) -> "DetectorConfig":
        if self.threshold_window_min_px > self.threshold_window_max_px:
            raise ValueError(
                f"threshold_window_min_px {self.threshold_window_min_px} exceeds threshold_window_max_px "
                f"{self.threshold_window_max_px}"
            )
        return self


class DepthConfig(_Config):
    """Depth refinement: a robust plane fit on the marker's depth pixels (ar_track_alvar's
    Kinect mode) gives the marker's normal and its distance; PnP keeps the in-plane rotation."""

    enabled: bool = Field(default=True, description="off: PnP only (also used when a frame has no depth)")
    inner_fraction: float = Field(
        default=0.85,
        gt=0.1,
        le=1.0,
        description="sample the quad shrunk to this fraction about its centre: edge pixels mix marker and background depth",
    )
    max_points: int = Field(default=600, ge=10, description="at most this many depth pixels per marker (even stride)")
    min_points: int = Field(default=25, ge=3, description="fewer valid depth pixels than this: keep the PnP pose")
    ransac_iterations: int = Field(default=64, ge=1, description="RANSAC plane hypotheses per marker")
    inlier_threshold_m: float = Field(
        default=0.004, gt=0.0, description="point-to-plane distance counted as an inlier (about 2-3 sigma of depth noise at 1 m)"
    )
    min_inlier_fraction: float = Field(
        default=0.5, gt=0.0, le=1.0, description="fewer inliers than this: the depth is not the marker's plane (occluder)"
    )
    min_depth_m: float = Field(default=0.2, ge=0.0, description="nearer depth readings are invalid (sensor minimum range)")
    max_depth_m: float = Field(default=6.0, gt=0.0, description="farther readings are invalid")
    max_pnp_disagreement_m: float = Field(
        default=0.05,
        gt=0.0,
        description="depth and PnP centres further apart than this: the depth is not the marker's; keep PnP",
    )
    max_normal_disagreement_deg: float = Field(
        default=40.0, gt=0.0, le=180.0, description="plane normal further than this from both PnP solutions' normals: keep PnP"
    )
    joint_refinement: bool = Field(
        default=True,
        description="finish with a maximum-likelihood fit of corners and depth points together "
        "(off: the plane's normal and distance with PnP's in-plane rotation, ar_track_alvar's way)",
    )
    corner_sigma_px: float = Field(
        default=0.15, gt=0.0, description="corner noise assumed by the joint fit when the detector did not measure it"
    )
    min_corner_sigma_px: float = Field(
        default=0.03, gt=0.0, description="floor of the measured corner noise (rendering and lens-model errors the edge scatter misses)"
    )
    noise_at_0_4m_m: float = Field(default=0.0012, ge=0.0, description="depth noise at 0.4 m (Kinect v1: Nguyen et al. 2012)")
    noise_quadratic_m_per_m2: float = Field(default=0.0019, ge=0.0, description="growth of depth noise with (z - 0.4 m)^2")
    quantization_m: float = Field(default=0.001, ge=0.0, description="depth unit of the sensor (adds step/sqrt(12) noise)")
    seed: int = Field(default=0, description="RANSAC seed; each marker's generator is seeded from (seed, stamp_ns, id)")

    @model_validator(mode="after")
    def _range(self) -> "DepthConfig":
        if self.min_depth_m >= self.max_depth_m:
            raise ValueError(f"min_depth_m {self.min_depth_m} must be below max_depth_m {self.max_depth_m}")
        return self


class FusionConfig(_Config):
    """Several markers of one object -> one object pose."""

    position_gate_m: float = Field(
        default=0.02, gt=0.0, description="a marker's object pose further than this from the consensus is an outlier"
    )
    angle_gate_deg: float = Field(default=10.0, gt=0.0, description="same, for orientation")
    rotation_weight_m_per_rad: float = Field(
        default=0.1, gt=0.0, description="metres one radian counts for when ranking poses by distance (medoid)"
    )


class TrackerConfig(_Config):
    """Temporal filtering per object (see :mod:`services.perception.track`).

    A new observation is accepted when it agrees with the last accepted pose within a
    speed-bounded gate, or when ``min_support`` unconfirmed observations (itself included)
    agree with each other; otherwise it is a suspected outlier and the last accepted pose is
    held. The published pose is the mean of the window's observations within the smoothing
    gate of the newest accepted one, so a still object is averaged and a moving one follows
    without lag.
    """

    window: int = Field(default=5, ge=1, description="observations kept per object")
    min_support: int = Field(
        default=2, ge=1, description="agreeing unconfirmed observations (itself included) to accept a jump or a first sighting; 1 disables outlier rejection"
    )
    position_gate_m: float = Field(default=0.02, gt=0.0, description="agreement gate at zero elapsed time (noise)")
    angle_gate_deg: float = Field(default=8.0, gt=0.0, description="agreement gate at zero elapsed time (noise)")
    max_speed_m_s: float = Field(default=0.5, ge=0.0, description="the gate grows with elapsed time at this speed (a carried object; teleoperated demonstrations stay below)")
    max_angular_speed_deg_s: float = Field(default=90.0, ge=0.0, description="the gate grows at this angular speed")
    max_position_gate_m: float = Field(default=0.25, gt=0.0, description="cap of the grown gate")
    max_angle_gate_deg: float = Field(default=60.0, gt=0.0, description="cap of the grown gate")
    smoothing_position_m: float = Field(
        default=0.006, ge=0.0, description="window observations this close to the newest are averaged with it (still object)"
    )
    smoothing_angle_deg: float = Field(default=3.0, ge=0.0, description="same, for orientation")
    confidence_half_life_s: float = Field(
        default=2.0, gt=0.0, description="an unseen object's confidence halves every this many seconds of sim time"
    )

    @model_validator(mode="after")
    def _support(self) -> "TrackerConfig":
        if self.min_support > self.window:
            raise ValueError(f"min_support {self.min_support} cannot exceed window {self.window}")
        return self


class PerceptionConfig(_Config):
    """Everything the perception service needs."""

    bus: BusConfig = Field(default_factory=BusConfig)
    marker_map: MarkerMap = Field(default_factory=dict, description="object name -> its markers")
    detector: DetectorConfig = Field(default_factory=DetectorConfig)
    depth: DepthConfig = Field(default_factory=DepthConfig)
    fusion: FusionConfig = Field(default_factory=FusionConfig)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)

    @model_validator(mode="after")
    def _unique_ids(self) -> "PerceptionConfig":
        owner: dict[int, str] = {}
        size = dictionary_size(self.detector.dictionary)
        for name, markers in self.marker_map.items():
            if not name:
                raise ValueError("an object in the marker map has an empty name")
            if not markers:
                raise ValueError(f"object {name!r} has no markers")
            for marker in markers:
                if marker.id >= size:
                    raise ValueError(f"marker id {marker.id} of {name!r} is not in {self.detector.dictionary} (ids 0..{size - 1})")
                if marker.id in owner:
                    raise ValueError(f"marker id {marker.id} is on both {owner[marker.id]!r} and {name!r}")
                owner[marker.id] = name
        return self

    def marker_owner(self) -> dict[int, tuple[str, MarkerSpec]]:
        """marker id -> (object name, its spec)."""
        return {m.id: (name, m) for name, markers in self.marker_map.items() for m in markers}


def dictionary_size(name: str) -> int:
    """Number of markers in an OpenCV predefined dictionary."""
    import cv2

    return int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name)).bytesList.shape[0])


def parse_marker_map(raw: Mapping[str, Any]) -> MarkerMap:
    """A marker map from plain data: ``{object: [{"id", "side_m", "object_from_marker"}]}``;
    ``object_from_marker`` may be a :class:`Pose`, its dict, or ``[x, y, z, qx, qy, qz, qw]``."""
    out: MarkerMap = {}
    try:
        for name, markers in raw.items():
            specs = []
            for entry in markers:
                if isinstance(entry, MarkerSpec):
                    specs.append(entry)
                    continue
                item = dict(entry)
                offset = item.get("object_from_marker")
                if isinstance(offset, (list, tuple)):
                    item["object_from_marker"] = Pose.from_list(offset)
                specs.append(MarkerSpec.model_validate(item))
            out[str(name)] = specs
    except (ValidationError, ValueError, TypeError, AttributeError) as exc:
        raise PerceptionConfigError(f"bad marker map: {str(exc).splitlines()[0]}") from None
    return out


def load_config(path: Path | None = None, **overrides: Any) -> PerceptionConfig:
    """A config from a JSON or YAML file (or defaults), with top-level fields overridden."""
    data: dict[str, Any] = {}
    if path is not None:
        try:
            text = Path(path).read_text()
        except OSError as exc:
            raise PerceptionConfigError(f"cannot read perception config {path}: {exc.strerror}") from None
        try:
            if Path(path).suffix in {".yaml", ".yml"}:
                import yaml

                data = yaml.safe_load(text) or {}
            else:
                data = json.loads(text)
        except Exception as exc:  # json and yaml raise different families
            raise PerceptionConfigError(f"cannot parse perception config {path}: {str(exc).splitlines()[0]}") from None
        if not isinstance(data, dict):
            raise PerceptionConfigError(f"perception config {path} must hold a mapping")
    data.update(overrides)
    if "marker_map" in data and not isinstance(data["marker_map"], dict):
        raise PerceptionConfigError("marker_map must map object names to marker lists")
    if "marker_map" in data:
        data["marker_map"] = parse_marker_map(data["marker_map"])
    if isinstance(data.get("bus"), BusConfig):
        data["bus"] = data["bus"].model_dump()
    try:
        return PerceptionConfig.model_validate(data)
    except ValidationError as exc:
        lines = [
            f"{'.'.join(map(str, e['loc']))}: {e['msg']}" if e["loc"] else str(e["msg"]).removeprefix("Value error, ")
            for e in exc.errors()
        ]
        raise PerceptionConfigError("bad perception config: " + "; ".join(lines)) from None
