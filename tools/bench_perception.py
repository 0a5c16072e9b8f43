"""`lfd bench perception`: marker pose accuracy, detection rate and cost per image (one JSON).

Scenes come from scene sources:

* ``synthetic``: frames rendered by :mod:`services.perception.synthetic` (Kinect-like camera,
  gamma, blur, sensor noise, Kinect depth noise), random marker poses with exact ground truth;
* ``sapien``: the simulated tasks' configurations (``sim.tasks``), rendered by the PR2's
  head camera in SAPIEN (:class:`sim.world.World`), ground truth from the simulator's object
  poses and the tasks' fiducials. Rendering is on the CPU (lavapipe): about 20 s to start.

Every frame goes through :class:`services.perception.pipeline.PerceptionPipeline`, the code
the service runs. A marker is *in view* when its whole square projects inside the image, its
face is turned less than ``--max-view-angle-deg`` from the camera and nothing is in front of
it (the rendered depth at its centre matches). Errors are over the markers in view that were
detected: position in metres (``torso_from_marker`` and ``camera_from_marker`` errors are
equal: the camera pose is exact), orientation as the angle of the relative rotation.
Targets: median / 95th percentile position 5 / 15 mm, orientation 2 / 5 degrees; time per
image well inside the 200 ms of a 5 Hz camera (``meets_targets`` asks for a 95th percentile of
CPU time per image under half of it; wall time is reported too but depends on the host's load,
which the report records).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Protocol

import cv2
import numpy as np

from robot.transforms import invert_transform, rotation_angle_rad
from schemas.conversions import pose_from_matrix
from schemas.messages import CameraImage, CameraIntrinsics
from services.perception import synthetic as syn
from services.perception.config import MarkerMap, MarkerSpec, PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline

log = logging.getLogger("bench.perception")

TARGETS = {
    "position_median_mm": 5.0,
    "position_p95_mm": 15.0,
    "orientation_median_deg": 2.0,
    "orientation_p95_deg": 5.0,
    "ms_per_image_5hz_budget": 200.0,
}


@dataclass(frozen=True)
class BenchScene:
    """One frame with its truth. ``truth``: marker id -> ``(camera_from_marker (4, 4), side_m)``
    of every marker in the scene; ``in_view``: the ids a perfect detector would see."""

    group: str
    image: CameraImage
    marker_map: MarkerMap
    truth: dict[int, tuple[np.ndarray, float]]
    in_view: frozenset[int]


class SceneSource(Protocol):
    """Where benchmark frames come from."""

    name: str

    def scenes(self) -> Iterator[BenchScene]:
        """Frames in a fixed order (seeded)."""


def markers_in_view(
    truth: dict[int, tuple[np.ndarray, float]],
    *,
    intrinsics: CameraIntrinsics,
    depth_m: np.ndarray | None,
    max_view_angle_deg: float,
) -> frozenset[int]:
    """Ids whose square projects fully inside the image, faces the camera within the angle,
    and (with a depth image) is not hidden: the depth at its centre is its own within 1 cm."""
    k = np.array([[intrinsics.fx, 0, intrinsics.cx], [0, intrinsics.fy, intrinsics.cy], [0, 0, 1.0]])
    seen = set()
    for marker_id, (pose, side) in truth.items():
        h = side / 2
        corners = pose[:3, :3] @ np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]]).T + pose[:3, 3:4]
        if np.any(corners[2] <= 0.05):
            continue
        pixels = (k @ corners)[:2] / corners[2]
        if np.any(pixels < 1) or np.any(pixels[0] > intrinsics.width - 2) or np.any(pixels[1] > intrinsics.height - 2):
            continue
        view = pose[:3, 3] / np.linalg.norm(pose[:3, 3])
        if np.degrees(np.arccos(np.clip(-view @ pose[:3, 2], -1, 1))) > max_view_angle_deg:
            continue
        if depth_m is not None:
            centre = k @ pose[:3, 3]
            u, v = int(round(centre[0] / centre[2])), int(round(centre[1] / centre[2]))
            measured = float(depth_m[v, u])
            if measured > 0 and abs(measured - pose[2, 3]) > 0.01:
                continue
        seen.add(marker_id)
    return frozenset(seen)


# --------------------------------------------------------------------------- synthetic source


@dataclass
class SyntheticSource:
    """Random marker poses over a few families of viewing conditions (seeded)."""

    frames_per_family: int = 20
    seed: int = 0
    max_view_angle_deg: float = 70.0
    name: str = "synthetic"
    #: family -> (distance range m, max tilt deg, marker side m, render settings overrides)
    families: dict[str, tuple[tuple[float, float], float, float, dict]] = field(
        default_factory=lambda: {
            "near-table": ((0.5, 0.9), 60.0, 0.045, {}),
            "far-small": ((0.8, 1.2), 50.0, 0.03, {"blur_sigma_px": 0.8}),
            "jpeg-noisy": ((0.6, 1.2), 55.0, 0.04, {"color_encoding": "jpeg", "noise_sigma_gray": 4.0}),
            "board": ((0.9, 1.5), 25.0, 0.06, {}),
        }
    )

    def scenes(self) -> Iterator[BenchScene]:
        rng = np.random.default_rng(self.seed)
        for family, (distance, tilt, side, overrides) in self.families.items():
            marker_map = {f"object_{i}": [MarkerSpec(id=i, side_m=side)] for i in range(4)}
            settings = syn.RenderSettings(**overrides)
            for k in range(self.frames_per_family):
                truth = {i: (syn.random_marker_pose(rng, distance_m=distance, max_tilt_deg=tilt), side) for i in range(4)}
                patches = [syn.Patch(camera_from_patch=p, marker_id=i, side_m=s) for i, (p, s) in truth.items()]
                image = syn.render(patches, settings=settings, rng=rng, stamp_ns=k)
                depth_m = cv2.imdecode(np.frombuffer(image.depth, np.uint8), cv2.IMREAD_UNCHANGED) * image.depth_scale_m
                yield BenchScene(
                    group=family,
                    image=image,
                    marker_map=marker_map,
                    truth=truth,
                    in_view=markers_in_view(truth, intrinsics=image.intrinsics, depth_m=depth_m,
                                            max_view_angle_deg=self.max_view_angle_deg),
                )


# --------------------------------------------------------------------------- SAPIEN source


@dataclass
class SapienSource:
    """The simulated tasks' configurations rendered by the PR2's head camera.

    Per task: its ``demo`` configuration set (if any) and ``seeds`` sampler draws, each
    rendered after ``settle_ticks`` control ticks.
    """

    tasks: tuple[str, ...] | None = None
    seeds: tuple[int, ...] = (1000, 1001, 1002)
    settle_ticks: int = 20
    max_view_angle_deg: float = 70.0
    name: str = "sapien"

    def scenes(self) -> Iterator[BenchScene]:
        from sim.camera import encode_color, encode_depth_png16
        from sim.marker_map import marker_map_document
        from sim.tasks import make_task, task_names
        from sim.world import World

        world = World()
        try:
            for task_name in self.tasks or task_names():
                task = make_task(task_name)
                marker_map = parse_marker_map(marker_map_document(task_name))
                configs = list(task.configuration_sets().get("demo", ())) + [f"seed-{s}" for s in self.seeds]
                for config in configs:
                    world.reset(task_name, config=config)
                    world.step(ticks=self.settle_ticks)
                    frame = world.render()
                    cam = world.camera_config
                    torso_from_camera = world.torso_from_camera()
                    camera_from_torso = invert_transform(torso_from_camera)
                    truth = {
                        fid.marker_id: (camera_from_torso @ world.object_pose(name) @ fid.object_from_marker, fid.size_m)
                        for name, fiducials in world.fiducials().items()
                        for fid in fiducials
                    }
                    intrinsics = CameraIntrinsics(width=cam.width, height=cam.height, fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy)
                    image = CameraImage(
                        stamp_ns=world.time_ns,
                        intrinsics=intrinsics,
                        torso_from_camera=pose_from_matrix(torso_from_camera),
                        color_encoding="png",
                        color=encode_color(frame.color),
                        depth_encoding="png16",
                        depth=encode_depth_png16(frame.depth_m),
                        depth_scale_m=0.001,
                    )
                    yield BenchScene(
                        group=f"{task_name}/{config}",
                        image=image,
                        marker_map=marker_map,
                        truth=truth,
                        in_view=markers_in_view(truth, intrinsics=intrinsics, depth_m=frame.depth_m,
                                                max_view_angle_deg=self.max_view_angle_deg),
                    )
        finally:
            world.close()


SOURCES = {"synthetic": SyntheticSource, "sapien": SapienSource}


# --------------------------------------------------------------------------- evaluation


def _summary(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p95": None, "max": None}
    array = np.asarray(values)
    return {
        "median": round(float(np.median(array)), 4),
        "p95": round(float(np.percentile(array, 95)), 4),
        "max": round(float(array.max()), 4),
    }


def evaluate(source: SceneSource, cfg_overrides: dict | None = None) -> dict:
    """Run every scene of ``source`` through the pipeline; the JSON-ready report."""
    pipelines: dict[str, PerceptionPipeline] = {}
    position_mm: list[float] = []
    angle_deg: list[float] = []
    wall_ms: list[float] = []
    cpu_ms: list[float] = []
    groups: dict[str, dict[str, list[float] | int]] = {}
    in_view_total = detected_total = false_total = frames = 0
    for scene in source.scenes():
        key = json.dumps({k: [m.model_dump(mode="json") for m in v] for k, v in sorted(scene.marker_map.items())})
        if key not in pipelines:
            pipelines[key] = PerceptionPipeline(PerceptionConfig(marker_map=scene.marker_map, **(cfg_overrides or {})))
        pipeline = pipelines[key]
        wall0, cpu0 = time.perf_counter(), time.process_time()
        pipeline.process(scene.image)
        wall_ms.append((time.perf_counter() - wall0) * 1000)
        cpu_ms.append((time.process_time() - cpu0) * 1000)
        frames += 1
        group = groups.setdefault(scene.group.split("/")[0], {"in_view": 0, "detected": 0, "position_mm": [], "angle_deg": []})
        found = {p.marker_id: p for p in pipeline.last_marker_poses}
        false_total += sum(1 for marker_id in found if marker_id not in scene.truth)
        for marker_id in scene.in_view:
            in_view_total += 1
            group["in_view"] += 1
            pose = found.get(marker_id)
            if pose is None:
                continue
            detected_total += 1
            group["detected"] += 1
            truth = scene.truth[marker_id][0]
            err_mm = float(np.linalg.norm(pose.camera_from_marker[:3, 3] - truth[:3, 3])) * 1000
            err_deg = float(np.degrees(rotation_angle_rad(pose.camera_from_marker, truth)))
            position_mm.append(err_mm)
            angle_deg.append(err_deg)
            group["position_mm"].append(err_mm)
            group["angle_deg"].append(err_deg)
        print(f"[{source.name}] {scene.group}: {len(found)} found, {len(scene.in_view)} in view", file=sys.stderr)
    position = _summary(position_mm)
    angle = _summary(angle_deg)
    ms = _summary(wall_ms)
    cpu = _summary(cpu_ms)
    meets = (
        position["median"] is not None
        and position["median"] <= TARGETS["position_median_mm"]
        and position["p95"] <= TARGETS["position_p95_mm"]
        and angle["median"] <= TARGETS["orientation_median_deg"]
        and angle["p95"] <= TARGETS["orientation_p95_deg"]
        and cpu["p95"] <= TARGETS["ms_per_image_5hz_budget"] / 2  # CPU time: wall time depends on the host's load
    )
    problems: dict[str, int] = {}
    fallbacks: dict[str, int] = {}
    for pipeline in pipelines.values():
        for kind, count in pipeline.problems.counts.items():
            problems[kind] = problems.get(kind, 0) + count
        for reason, count in pipeline.depth_fallbacks.items():
            fallbacks[reason] = fallbacks.get(reason, 0) + count
    return {
        "frames": frames,
        "markers_in_view": in_view_total,
        "markers_detected": detected_total,
        "detection_rate": round(detected_total / in_view_total, 4) if in_view_total else None,
        "false_detections": false_total,
        "position_error_mm": position,
        "orientation_error_deg": angle,
        "ms_per_image": {"wall": ms, "cpu": cpu},
        "meets_targets": bool(meets),
        "bad_input": problems,
        "depth_not_used": fallbacks,
        "groups": {
            name: {
                "detection_rate": round(g["detected"] / g["in_view"], 4) if g["in_view"] else None,
                "markers_in_view": g["in_view"],
                "position_error_mm": _summary(g["position_mm"]),
                "orientation_error_deg": _summary(g["angle_deg"]),
            }
            for name, g in groups.items()
        },
    }


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--source", choices=["synthetic", "sapien", "both"], default="both",
        help="scene source (default both; 'sapien' needs sim's camera and tasks)",
    )
    parser.add_argument("--frames", type=int, default=20, help="synthetic frames per family (default 20)")
    parser.add_argument("--seed", type=int, default=0, help="synthetic scene seed")
    parser.add_argument("--tasks", nargs="*", help="simulated tasks (default: every registered one)")
    parser.add_argument("--sapien-seeds", type=int, nargs="*", default=[1000, 1001, 1002], help="sampler draws per task")
    parser.add_argument("--no-depth", action="store_true", help="PnP only (no depth refinement)")


def run(args: argparse.Namespace) -> int:
    if args.frames < 1:
        print("lfd bench perception: --frames must be at least 1", file=sys.stderr)
        return 2
    overrides = {"depth": {"enabled": False}} if args.no_depth else None
    report: dict = {
        "benchmark": "perception",
        "targets": TARGETS,
        "host": {"cpus": os.cpu_count(), "load_average_1min": round(os.getloadavg()[0], 2)},
    }
    names = ["synthetic", "sapien"] if args.source == "both" else [args.source]
    for name in names:
        if name == "synthetic":
            source: SceneSource = SyntheticSource(frames_per_family=args.frames, seed=args.seed)
        else:
            source = SapienSource(tasks=tuple(args.tasks) if args.tasks else None, seeds=tuple(args.sapien_seeds))
        try:
            report[name] = evaluate(source, overrides)
        except Exception as exc:  # a source that cannot run (no SAPIEN, no tasks) is reported, not fatal
            if args.source != "both":
                print(f"lfd bench perception: the {name} source failed: {exc}", file=sys.stderr)
                return 1
            report[name] = {"error": f"{type(exc).__name__}: {exc}"}
    print(json.dumps(report, indent=2))
    return 0
