"""The PR2 head RGB-D camera (Kinect-like) rendered on the CPU, and image encoding helpers.

The camera is mounted on the head's optical frame link (:data:`robot.model.HEAD_CAMERA_LINK`,
z forward, x right, y down). SAPIEN's camera frame is x forward, y left, z up, so the camera
sits on the link with the fixed rotation :data:`OPTICAL_FROM_SAPIEN_CAMERA`.
Depth is the z coordinate in the optical frame (metres); 0 where nothing was hit.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import sapien

from sim.errors import CameraError

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole intrinsics in pixels (Kinect-like defaults: 640x480, f 525, centre 319.5, 239.5);
    near_m / far_m clip the rendered depth (m)."""

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    near_m: float = 0.05
    far_m: float = 6.0
    #: SAPIEN shader pack. "minimal" renders colour plus integer-millimetre camera-space
    #: positions about 2.5x faster than "default" on lavapipe (no shadows, no normals);
    #: the choice is process-wide in SAPIEN and applies to cameras created afterwards.
    shader_dir: str = "minimal"

    def matrix(self) -> np.ndarray:
        """(3, 3) intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


#: (4, 4) SAPIEN camera frame (x fwd, y left, z up) in the optical frame (z fwd, x right, y down).
OPTICAL_FROM_SAPIEN_CAMERA = np.array(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


@dataclass(frozen=True)
class RgbdFrame:
    """One rendered frame. color: (H, W, 3) uint8 RGB. depth_m: (H, W) float32 metres along
    the optical axis, 0 = no return."""

    color: np.ndarray
    depth_m: np.ndarray


class HeadCamera:
    """A SAPIEN camera mounted on a link entity."""

    def __init__(self, scene: sapien.Scene, mount: sapien.Entity, config: CameraConfig = CameraConfig()) -> None:
        if config.width <= 0 or config.height <= 0 or config.fx <= 0 or config.fy <= 0:
            raise CameraError(f"invalid camera intrinsics {config}")
        self.config = config
        self._scene = scene
        if config.shader_dir not in ("minimal", "default"):
            raise CameraError(f"unsupported shader '{config.shader_dir}' (minimal or default)")
        sapien.render.set_camera_shader_dir(config.shader_dir)
        self._camera = scene.add_mounted_camera(
            "head_rgbd",
            mount,
            sapien.Pose(OPTICAL_FROM_SAPIEN_CAMERA),
            config.width,
            config.height,
            1.0,  # fovy, replaced by the intrinsics below
            config.near_m,
            config.far_m,
        )
        self._camera.set_perspective_parameters(
            config.near_m, config.far_m, config.fx, config.fy, config.cx, config.cy, 0.0
        )

    def render(self) -> RgbdFrame:
        """Render colour and depth of the current scene state."""
        self._scene.update_render()
        self._camera.take_picture()
        rgba = self._camera.get_picture("Color")  # (H, W, 4) float in [0, 1]
        color = (np.clip(rgba[..., :3], 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
        if self.config.shader_dir == "minimal":
            # (H, W, 4) int32: camera-space position in mm (OpenGL: z backwards) + segmentation
            position_mm = self._camera.get_picture("PositionSegmentation")
            depth = (-position_mm[..., 2]).astype(np.float32) * 1e-3
        else:
            position = self._camera.get_picture("Position")  # (H, W, 4) float, OpenGL camera frame
            depth = (-position[..., 2]).astype(np.float32)
        depth[(depth <= 0) | (depth >= self.config.far_m) | ~np.isfinite(depth)] = 0.0
        return RgbdFrame(color=color, depth_m=depth)


def encode_color(color: np.ndarray, *, encoding: str = "png", jpeg_quality: int = 90) -> bytes:
    """(H, W, 3) uint8 RGB -> PNG or JPEG bytes."""
    import cv2

    if color.dtype != np.uint8 or color.ndim != 3 or color.shape[2] != 3:
        raise CameraError(f"colour image must be (H, W, 3) uint8, got {color.shape} {color.dtype}")
    bgr = color[..., ::-1]
    if encoding == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    elif encoding == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    else:
        raise CameraError(f"unknown colour encoding '{encoding}' (png or jpeg)")
    if not ok:
        raise CameraError(f"{encoding} encoding failed")
    return buf.tobytes()


def decode_color(data: bytes) -> np.ndarray:
    """PNG/JPEG bytes -> (H, W, 3) uint8 RGB."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise CameraError("cannot decode colour image")
    return img[..., ::-1].copy()


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """(H, W) metres -> (H, W) uint16 millimetres (0 = no return; clipped at 65.535 m)."""
    mm = np.rint(np.nan_to_num(np.asarray(depth_m, dtype=np.float64), nan=0.0) * 1000.0)
    return np.clip(mm, 0, 65535).astype(np.uint16)


def encode_depth_png16(depth_m: np.ndarray) -> bytes:
    """(H, W) float metres -> lossless 16-bit PNG of millimetres (depth_scale 0.001 m)."""
    import cv2

    if np.asarray(depth_m).ndim != 2:
        raise CameraError(f"depth must be (H, W), got shape {np.asarray(depth_m).shape}")
    ok, buf = cv2.imencode(".png", depth_to_mm(depth_m), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise CameraError("16-bit PNG encoding failed")
    return buf.tobytes()


def decode_depth_png16(data: bytes) -> np.ndarray:
    """16-bit PNG bytes -> (H, W) uint16 millimetres."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16:
        raise CameraError("cannot decode a 16-bit depth PNG")
    return img
