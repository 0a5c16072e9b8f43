from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from sim.camera import (
    CameraConfig,
    decode_color,
    decode_depth_png16,
    depth_to_mm,
    encode_color,
    encode_depth_png16,
)
from sim.errors import CameraError
from sim.fiducials import aruco_dictionary, detector_parameters
from sim.tasks import make_task, task_names


@pytest.fixture(scope="module")
def shot(shared_camera_world):
    """One render of pick-place demo-1 after 20 ticks, with the camera pose, object poses and
    fiducials it was rendered at (tests read these, not the shared world, which other tests reset)."""
    world = shared_camera_world
    world.reset("pick-place", config="demo-1")
    world.step(ticks=20)
    return SimpleNamespace(
        frame=world.render(),
        torso_from_camera=world.torso_from_camera(),
        object_poses={name: world.object_pose(name) for name in {*world.object_poses(), *world.fiducials()}},
        fiducials=world.fiducials(),
        camera_config=world.camera_config,
    )


@pytest.fixture(scope="module")
def frame(shot):
    return shot.frame


def test_frame_shapes_and_intrinsics(shot, frame):
    cfg = shot.camera_config
    assert (cfg.width, cfg.height, cfg.fx, cfg.fy, cfg.cx, cfg.cy) == (640, 480, 525.0, 525.0, 319.5, 239.5)
    assert frame.color.shape == (480, 640, 3) and frame.color.dtype == np.uint8
    assert frame.depth_m.shape == (480, 640) and frame.depth_m.dtype == np.float32
    assert np.count_nonzero(frame.depth_m) > 0.9 * frame.depth_m.size  # the table fills the view


def test_optical_frame_convention_and_depth(shot, frame):
    """Project the red block's top centre with K and torso_from_camera: the pixel must be
    red-ish and its depth must match the optical-frame z (z forward, x right, y down)."""
    torso_from_camera = shot.torso_from_camera
    z_axis = torso_from_camera[:3, 2]
    assert z_axis[0] > 0.4 and z_axis[2] < -0.4  # looks forward and down
    assert torso_from_camera[1, 0] < -0.9  # image x points to the robot's right
    red = shot.object_poses["red_block"]
    top = red @ np.array([0.0, 0.0, 0.0225, 1.0])
    in_camera = np.linalg.inv(torso_from_camera) @ top
    uvw = shot.camera_config.matrix() @ in_camera[:3]
    u, v = (uvw[:2] / uvw[2]).round().astype(int)
    assert 0 <= u < 640 and 0 <= v < 480
    assert frame.depth_m[v, u] == pytest.approx(in_camera[2], abs=0.005)
    # the left (+y torso) block must appear left of the right one in the image
    green = shot.object_poses["green_block"]
    g = shot.camera_config.matrix() @ (np.linalg.inv(torso_from_camera) @ green[:, 3])[:3]
    assert (red[1, 3] > green[1, 3]) == (u < g[0] / g[2])


def test_every_marker_of_the_task_is_detected(shot, frame):
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(), detector_parameters())
    expected = {f.marker_id for fids in shot.fiducials.values() for f in fids}
    assert expected == {0, 1, 10, 11}
    _corners, ids, _rejected = detector.detectMarkers(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY))
    assert ids is not None and set(ids.ravel().tolist()) == expected
    # a mirrored image must not decode: the texture orientation is what makes them readable
    _c, mirrored_ids, _r = detector.detectMarkers(cv2.flip(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY), 1))
    assert mirrored_ids is None or not (set(mirrored_ids.ravel().tolist()) & expected)


def test_detected_corners_match_the_marker_geometry(shot, frame):
    """Each marker's detected corners (ArUco order TL, TR, BR, BL) are the projections of
    (-s, s), (s, s), (s, -s), (-s, -s) in its ``object_from_marker`` frame: size, placement and
    orientation as documented in sim.fiducials, which is what perception's PnP relies on."""
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(), detector_parameters())
    corners, ids, _ = detector.detectMarkers(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY))
    found = {int(i): c[0] for i, c in zip(ids.ravel(), corners)}
    camera_from_torso = np.linalg.inv(shot.torso_from_camera)
    k = shot.camera_config.matrix()
    for name, fiducials in shot.fiducials.items():
        for fid in fiducials:
            s = fid.size_m / 2
            square = np.array([[-s, s, 0, 1], [s, s, 0, 1], [s, -s, 0, 1], [-s, -s, 0, 1]]).T
            in_camera = (camera_from_torso @ shot.object_poses[name] @ fid.object_from_marker @ square)[:3]
            uv = k @ in_camera
            projected = (uv[:2] / uv[2]).T
            assert np.abs(projected - found[fid.marker_id]).max() < 2.0, (name, fid.marker_id)


@pytest.mark.parametrize("task_name", [t for t in task_names() if t != "pick-place"])
def test_every_marker_of_the_other_tasks_is_detected(camera_world, task_name):
    camera_world.reset(task_name, config=make_task(task_name).configuration_sets()["demo"][0])
    camera_world.step(ticks=20)
    image = cv2.cvtColor(camera_world.render().color, cv2.COLOR_RGB2GRAY)
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(), detector_parameters())
    _corners, ids, _rejected = detector.detectMarkers(image)
    expected = {f.marker_id for fids in camera_world.fiducials().values() for f in fids}
    assert ids is not None and set(ids.ravel().tolist()) == expected


def test_png_encodings_round_trip(frame):
    assert np.array_equal(decode_color(encode_color(frame.color)), frame.color)
    jpeg = decode_color(encode_color(frame.color, encoding="jpeg"))
    assert jpeg.shape == frame.color.shape and np.abs(jpeg.astype(int) - frame.color).mean() < 8
    mm = decode_depth_png16(encode_depth_png16(frame.depth_m))
    assert mm.dtype == np.uint16 and np.array_equal(mm, depth_to_mm(frame.depth_m))
    assert np.abs(mm * 1e-3 - frame.depth_m).max() <= 0.0005 + 1e-6
    with pytest.raises(CameraError):
        encode_color(frame.color, encoding="bmp")
    with pytest.raises(CameraError):
        encode_color(frame.depth_m)  # type: ignore[arg-type]
    with pytest.raises(CameraError):
        decode_depth_png16(b"not a png")
    assert CameraConfig().matrix()[0, 2] == 319.5
