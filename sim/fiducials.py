"""ArUco fiducials as textured quads on object faces.

A marker is a square visual-only quad, ``MARKER_LIFT_M`` in front of the face it sits on, with
the ArUco image (plus a white quiet zone) as its texture. The quad's texture coordinates are
chosen so that the image appears un-mirrored when the face is seen from outside: image
column u runs along the face's +x_face axis and image row v along -y_face, where the face
frame has z_face as the outward normal (verified by detection on a real render in the tests).

Conventions: ``object_from_marker`` (4, 4) puts the marker frame at the marker centre with
z out of the face, x along the image's rows to the right and y up the image, which is what
``cv2.solvePnP`` with ArUco's corner order (top-left, top-right, bottom-right, bottom-left)
and object points ``(-s/2, s/2), (s/2, s/2), (s/2, -s/2), (-s/2, -s/2)`` returns.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from sim.errors import TaskError

logger = logging.getLogger(__name__)

#: ArUco dictionary of every marker in the project.
ARUCO_DICTIONARY = "DICT_4X4_50"
ARUCO_DICTIONARY_SIZE = 50
#: How far the quad sits in front of its face (m): avoids z-fighting.
MARKER_LIFT_M = 0.0005
#: White quiet zone around the black marker, as a fraction of the black square's side.
QUIET_ZONE_FRACTION = 1.0 / 6.0  # one cell of the 6-cell (4x4 + border) marker
_MARKER_PIXELS = 48


def aruco_dictionary() -> object:
    import cv2

    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICTIONARY))


@dataclass(frozen=True)
class Fiducial:
    """One marker on an object.

    marker_id: ArUco id, unique across the scene. size_m: side of the black square (m).
    object_from_marker: (4, 4) marker frame (z out of the face) in the object frame.
    """

    marker_id: int
    size_m: float
    object_from_marker: np.ndarray

    def __post_init__(self) -> None:
        if not 0 <= self.marker_id < ARUCO_DICTIONARY_SIZE:
            raise TaskError(f"marker id {self.marker_id} outside {ARUCO_DICTIONARY} (0..{ARUCO_DICTIONARY_SIZE - 1})")
        if self.size_m <= 0:
            raise TaskError(f"marker size must be > 0 m, got {self.size_m}")


_FACE_AXES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]] = {
    # face: (x_face, y_face, z_face = outward normal) in the object frame
    "+z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-z": ((1, 0, 0), (0, -1, 0), (0, 0, -1)),
    "+x": ((0, 1, 0), (0, 0, 1), (1, 0, 0)),
    "-x": ((0, -1, 0), (0, 0, 1), (-1, 0, 0)),
    "+y": ((-1, 0, 0), (0, 0, 1), (0, 1, 0)),
    "-y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
}


def face_marker(
    *, marker_id: int, size_m: float, face: str, half_extents_m: tuple[float, float, float],
    offset_m: tuple[float, float] = (0.0, 0.0),
) -> Fiducial:
    """A marker centred on ``face`` ("+x", "-x", "+y", "-y", "+z", "-z") of a box with
    ``half_extents_m``, shifted by ``offset_m`` along the face's (x, y) axes.

    On the top face (+z) the image's up direction is the object's +y; on a side face it is +z.
    """
    try:
        x_axis, y_axis, z_axis = (np.asarray(a, dtype=float) for a in _FACE_AXES[face])
    except KeyError:
        raise TaskError(f"unknown face '{face}' (expected one of {sorted(_FACE_AXES)})") from None
    depth = float(np.abs(z_axis) @ np.asarray(half_extents_m, dtype=float))
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x_axis, y_axis, z_axis
    pose[:3, 3] = z_axis * depth + x_axis * offset_m[0] + y_axis * offset_m[1]
    return Fiducial(marker_id=marker_id, size_m=size_m, object_from_marker=pose)


@lru_cache(maxsize=64)
def marker_texture(marker_id: int) -> np.ndarray:
    """(H, W, 4) uint8 RGBA image: the ArUco marker inside a white quiet zone."""
    import cv2

    inner = cv2.aruco.generateImageMarker(aruco_dictionary(), marker_id, _MARKER_PIXELS)
    pad = int(round(_MARKER_PIXELS * QUIET_ZONE_FRACTION))
    gray = np.pad(inner, pad, constant_values=255)
    rgba = np.empty((*gray.shape, 4), dtype=np.uint8)
    rgba[..., :3] = gray[..., None]
    rgba[..., 3] = 255
    return rgba


def quad_outer_size_m(fiducial: Fiducial) -> float:
    """Side of the textured quad (black square plus quiet zone), metres."""
    return fiducial.size_m * (1.0 + 2.0 * QUIET_ZONE_FRACTION)


def marker_quad_mesh(fiducial: Fiducial) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (4, 3), triangles (2, 3), normals (4, 3), uvs (4, 2) of the marker's quad in
    the object frame. Texture column u grows along +x_marker, row v along -y_marker."""
    half = 0.5 * quad_outer_size_m(fiducial)
    corners_marker = np.array([[-half, half], [half, half], [half, -half], [-half, -half]])  # TL TR BR BL
    uvs = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    pose = fiducial.object_from_marker
    local = np.column_stack([corners_marker, np.full(4, MARKER_LIFT_M), np.ones(4)])
    vertices = (pose @ local.T).T[:, :3]
    normal = pose[:3, 2]
    # counter-clockwise seen from outside (along -normal): TL, BL, BR and TL, BR, TR
    triangles = np.array([[0, 3, 2], [0, 2, 1]], dtype=np.uint32)
    normals = np.tile(normal, (4, 1))
    return vertices.astype(np.float32), triangles, normals.astype(np.float32), uvs.astype(np.float32)


def detector_parameters() -> object:
    """``cv2.aruco.DetectorParameters`` that detect every marker of the tasks in a 640x480
    head-camera render (markers of 33 mm at about 0.8 m cover about 20 px; defaults miss a
    few at grazing angles)."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.minMarkerPerimeterRate = 0.01
    params.polygonalApproxAccuracyRate = 0.06
    params.adaptiveThreshWinSizeMin = 3
    params.adaptiveThreshWinSizeMax = 33
    params.adaptiveThreshWinSizeStep = 5
    params.perspectiveRemovePixelPerCell = 8
    params.minCornerDistanceRate = 0.02
    return params
