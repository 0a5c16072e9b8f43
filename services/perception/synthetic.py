"""Synthetic RGB-D frames of ArUco markers at known poses, for tests and the benchmark.

A scene is a set of planar patches (a white card carrying a marker, or a plain occluder) in
front of a textured table plane, seen by a Kinect-like camera (640x480, fx = fy = 525). The
colour image is rendered in linear light by warping each patch's texture with its homography
at 3x resolution and area-averaging down (pixels integrate light), blurred (optics),
gamma-encoded (sRGB-like, as cameras and SAPIEN's output are) and given sensor noise. The
depth image is exact ray-plane depth with the Kinect's axial noise
``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` m (Nguyen, Izadi and Lovell, 2012), 1 mm
quantisation, dropouts and invalid pixels along depth edges. Everything is drawn from the
numpy Generator passed in, so a seed fixes a scene exactly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from robot.transforms import make_transform
from schemas.conversions import pose_from_matrix
from schemas.messages import CameraImage, CameraIntrinsics

#: The Kinect-like head camera of the tests: 640x480, fx = fy = 525, centre (319.5, 239.5).
KINECT_INTRINSICS = CameraIntrinsics(width=640, height=480, fx=525.0, fy=525.0, cx=319.5, cy=239.5)


@dataclass(frozen=True)
class Patch:
    """A planar rectangle in the scene. ``camera_from_patch``: ``(4, 4)``, the patch in its own
    xy plane, z out of its visible face. A patch with ``marker_id`` is a white card whose
    centre carries that marker (black square ``side_m``) with a white margin of
    ``margin_fraction * side_m`` on each side; without, it is a uniform ``gray`` rectangle of
    ``size_m`` (an occluder: an arm, a hand)."""

    camera_from_patch: np.ndarray
    marker_id: int | None = None
    side_m: float = 0.05
    margin_fraction: float = 0.3
    size_m: tuple[float, float] = (0.1, 0.1)
    gray: int = 60

    @property
    def extent_m(self) -> tuple[float, float]:
        if self.marker_id is None:
            return self.size_m
        card = self.side_m * (1.0 + 2.0 * self.margin_fraction)
        return card, card


@dataclass(frozen=True)
class RenderSettings:
    """How a frame is rendered. Noise levels are those of a Kinect-class sensor."""

    intrinsics: CameraIntrinsics = field(default_factory=lambda: KINECT_INTRINSICS)
    dictionary: str = "DICT_4X4_50"
    supersample: int = 3
    gamma: float = 2.2
    blur_sigma_px: float = 0.6
    noise_sigma_gray: float = 2.0
    color_encoding: str = "png"
    jpeg_quality: int = 90
    with_depth: bool = True
    depth_scale_m: float = 0.001
    depth_noise: bool = True
    depth_dropout_fraction: float = 0.01
    depth_edge_jump_m: float = 0.03
    camera_from_table: np.ndarray | None = None


def _to_linear(encoded: np.ndarray, gamma: float) -> np.ndarray:
    """Gamma-encoded grey levels (0..255) -> linear light (0..255)."""
    return (255.0 * (np.clip(encoded, 0.0, 255.0) / 255.0) ** gamma).astype(np.float32)


def kinect_depth_sigma_m(z_m: np.ndarray) -> np.ndarray:
    """Axial noise of a Kinect v1 reading at depth ``z_m`` (metres)."""
    return 0.0012 + 0.0019 * (z_m - 0.4) ** 2


def default_table(camera_distance_m: float = 1.1, pitch_deg: float = 50.0) -> np.ndarray:
    """``camera_from_table`` for a camera looking down at a table ``camera_distance_m`` away
    along the optical axis, tilted ``pitch_deg`` from the table's normal."""
    tilt = Rotation.from_euler("x", 180.0 - pitch_deg, degrees=True).as_matrix()
    return make_transform(tilt, np.array([0.0, 0.0, camera_distance_m]))


def _patch_texture(patch: Patch, dictionary: cv2.aruco.Dictionary, px_per_m: float) -> tuple[np.ndarray, float, float]:
    """The patch's texture and its texel size ``(sx, sy)`` in metres."""
    width_m, height_m = patch.extent_m
    if patch.marker_id is None:
        w = max(4, int(round(width_m * px_per_m)))
        h = max(4, int(round(height_m * px_per_m)))
        return np.full((h, w), patch.gray, dtype=np.uint8), width_m / w, height_m / h
    bits = dictionary.markerSize + 2
    cell = max(4, int(np.ceil(patch.side_m * px_per_m / bits)))
    marker_px = cell * bits
    margin_px = int(round(patch.margin_fraction * marker_px))
    marker = cv2.aruco.generateImageMarker(dictionary, patch.marker_id, marker_px)
    card = np.full((marker_px + 2 * margin_px, marker_px + 2 * margin_px), 235, dtype=np.uint8)
    card[margin_px : margin_px + marker_px, margin_px : margin_px + marker_px] = np.where(marker > 127, 235, 25)
    texel_m = patch.side_m / marker_px
    return card, texel_m, texel_m


def _texture_to_image(patch: Patch, texture_shape: tuple[int, int], texel_m: tuple[float, float], camera_matrix: np.ndarray) -> np.ndarray:
    """Homography ``(3, 3)`` from texture pixel coordinates (centres at integers) to image pixels."""
    rows, cols = texture_shape
    sx, sy = texel_m
    width_m, height_m = cols * sx, rows * sy
    texture_to_plane = np.array([[sx, 0.0, -width_m / 2 + sx / 2], [0.0, -sy, height_m / 2 - sy / 2], [0.0, 0.0, 1.0]])
    rt = patch.camera_from_patch[:3][:, [0, 1, 3]]
    return camera_matrix @ rt @ texture_to_plane


def _plane_depth(camera_from_plane: np.ndarray, rays: np.ndarray) -> np.ndarray:
    """z of the plane along each ``(H, W, 3)`` ray ``[xn, yn, 1]``; inf where it misses."""
    normal = camera_from_plane[:3, 2]
    offset = normal @ camera_from_plane[:3, 3]
    denom = rays @ normal
    with np.errstate(divide="ignore", invalid="ignore"):
        z = offset / denom
    z[~np.isfinite(z) | (z <= 0)] = np.inf
    return z


def _inside(patch: Patch, rays: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Mask of rays whose hit point on the patch's plane lies inside the rectangle."""
    points = rays * np.where(np.isfinite(z), z, 0.0)[..., None]
    local = (points - patch.camera_from_patch[:3, 3]) @ patch.camera_from_patch[:3, :3]
    width_m, height_m = patch.extent_m
    return np.isfinite(z) & (np.abs(local[..., 0]) <= width_m / 2) & (np.abs(local[..., 1]) <= height_m / 2)


def render(
    patches: list[Patch],
    *,
    settings: RenderSettings,
    rng: np.random.Generator,
    stamp_ns: int = 0,
    torso_from_camera: np.ndarray | None = None,
) -> CameraImage:
    """One :class:`CameraImage` of ``patches`` (drawn far to near) over the table plane."""
    intr = settings.intrinsics
    s = settings.supersample
    k_high = np.array([[intr.fx * s, 0, intr.cx * s + (s - 1) / 2], [0, intr.fy * s, intr.cy * s + (s - 1) / 2], [0, 0, 1.0]])
    size_high = (intr.width * s, intr.height * s)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, settings.dictionary))

    # background: a low-frequency grey texture (table) and its depth
    coarse = rng.uniform(90, 170, size=(12, 16)).astype(np.float32)
    canvas = _to_linear(cv2.resize(coarse, size_high, interpolation=cv2.INTER_CUBIC), settings.gamma)
    us, vs = np.meshgrid(np.arange(intr.width, dtype=float), np.arange(intr.height, dtype=float))
    rays = np.dstack([(us - intr.cx) / intr.fx, (vs - intr.cy) / intr.fy, np.ones_like(us)])
    table = settings.camera_from_table if settings.camera_from_table is not None else default_table()
    depth = _plane_depth(table, rays)

    def centre_depth(p: Patch) -> float:
        return float(p.camera_from_patch[2, 3])

    for patch in sorted(patches, key=centre_depth, reverse=True):
        px_per_m = intr.fx * s / max(centre_depth(patch), 0.05) * 1.5
        texture, sx, sy = _patch_texture(patch, dictionary, px_per_m)
        homography = _texture_to_image(patch, texture.shape, (sx, sy), k_high)
        warped = cv2.warpPerspective(_to_linear(texture.astype(np.float32), settings.gamma), homography, size_high, flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.ones(texture.shape, np.float32), homography, size_high, flags=cv2.INTER_LINEAR)
        canvas = canvas * (1.0 - mask) + warped
        z = _plane_depth(patch.camera_from_patch, rays)
        hit = _inside(patch, rays, z)
        depth[hit] = z[hit]

    light = cv2.resize(canvas, (intr.width, intr.height), interpolation=cv2.INTER_AREA)
    if settings.blur_sigma_px > 0:
        light = cv2.GaussianBlur(light, (0, 0), settings.blur_sigma_px)
    gray = 255.0 * (np.clip(light, 0.0, 255.0) / 255.0) ** (1.0 / settings.gamma)
    gray = gray + rng.normal(0.0, settings.noise_sigma_gray, size=gray.shape)
    gray_u8 = np.clip(np.round(gray), 0, 255).astype(np.uint8)
    bgr = cv2.cvtColor(gray_u8, cv2.COLOR_GRAY2BGR)
    if settings.color_encoding == "jpeg":
        ok, color = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, settings.jpeg_quality])
    else:
        ok, color = cv2.imencode(".png", bgr)
    assert ok

    depth_bytes = None
    if settings.with_depth:
        z = depth.copy()
        valid = np.isfinite(z)
        if settings.depth_noise:
            z[valid] += rng.normal(0.0, 1.0, size=int(valid.sum())) * kinect_depth_sigma_m(z[valid])
        raw = np.zeros(z.shape, dtype=np.uint16)
        raw[valid] = np.clip(np.round(z[valid] / settings.depth_scale_m), 1, 65535).astype(np.uint16)
        if settings.depth_edge_jump_m > 0:
            finite = np.where(valid, depth, 1e3)
            jump = np.zeros(z.shape, dtype=bool)
            jump[:, 1:] |= np.abs(np.diff(finite, axis=1)) > settings.depth_edge_jump_m
            jump[1:, :] |= np.abs(np.diff(finite, axis=0)) > settings.depth_edge_jump_m
            raw[jump] = 0
        if settings.depth_dropout_fraction > 0:
            raw[rng.random(z.shape) < settings.depth_dropout_fraction] = 0
        ok, encoded = cv2.imencode(".png", raw)
        assert ok
        depth_bytes = encoded.tobytes()

    torso = torso_from_camera if torso_from_camera is not None else np.eye(4)
    return CameraImage(
        stamp_ns=stamp_ns,
        intrinsics=intr,
        torso_from_camera=pose_from_matrix(torso),
        color_encoding="jpeg" if settings.color_encoding == "jpeg" else "png",
        color=color.tobytes(),
        depth_encoding="png16" if depth_bytes is not None else None,
        depth=depth_bytes,
        depth_scale_m=settings.depth_scale_m,
    )


def facing_pose(position_m: np.ndarray, *, tilt_deg: float, tilt_axis_rad: float, spin_rad: float) -> np.ndarray:
    """``camera_from_marker`` at ``position_m`` (camera frame), its face turned towards the
    camera, then tilted by ``tilt_deg`` about an in-plane axis at ``tilt_axis_rad`` and spun by
    ``spin_rad`` about its normal."""
    view = position_m / np.linalg.norm(position_m)
    z_axis = -view
    up = np.array([0.0, -1.0, 0.0])
    x_axis = np.cross(up, z_axis)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    base = np.column_stack([x_axis, y_axis, z_axis])
    axis = np.array([np.cos(tilt_axis_rad), np.sin(tilt_axis_rad), 0.0])
    local = Rotation.from_rotvec(axis * np.radians(tilt_deg)) * Rotation.from_rotvec([0.0, 0.0, spin_rad])
    return make_transform(base @ local.as_matrix(), position_m)


def random_marker_pose(
    rng: np.random.Generator,
    *,
    intrinsics: CameraIntrinsics = KINECT_INTRINSICS,
    distance_m: tuple[float, float] = (0.6, 1.3),
    max_tilt_deg: float = 50.0,
    border_px: float = 60.0,
) -> np.ndarray:
    """A random ``camera_from_marker``, its centre at least ``border_px`` inside the image."""
    z = rng.uniform(*distance_m)
    u = rng.uniform(border_px, intrinsics.width - border_px)
    v = rng.uniform(border_px, intrinsics.height - border_px)
    position = np.array([(u - intrinsics.cx) / intrinsics.fx * z, (v - intrinsics.cy) / intrinsics.fy * z, z])
    return facing_pose(
        position,
        tilt_deg=float(rng.uniform(0.0, max_tilt_deg)),
        tilt_axis_rad=float(rng.uniform(0.0, 2 * np.pi)),
        spin_rad=float(rng.uniform(-np.pi, np.pi)),
    )


def occluder_between(camera_from_marker: np.ndarray, *, fraction: float = 0.5, size_m: float = 0.15) -> Patch:
    """A grey rectangle (an arm) ``fraction`` of the way from the camera to the marker, facing
    the camera, covering the marker's centre."""
    position = camera_from_marker[:3, 3] * fraction
    pose = facing_pose(position, tilt_deg=0.0, tilt_axis_rad=0.0, spin_rad=0.0)
    return Patch(camera_from_patch=pose, marker_id=None, size_m=(size_m, size_m), gray=70)
