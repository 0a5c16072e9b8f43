"""From one RGB-D frame to marker poses in the camera's optical frame (pure: no I/O).

Steps: decode and check the frame (:func:`decode_frame`), find ArUco markers
(:class:`MarkerDetector`), solve each marker's pose with IPPE square PnP, then refine it with
the depth image the way ar_track_alvar used the Kinect: a robust plane fit on the marker's
depth pixels gives the marker's normal and its distance; the PnP solution supplies the
in-plane rotation and resolves nothing else (:func:`estimate_marker_pose`).

Frames: the optical frame has z forward, x right, y down. A marker's frame is OpenCV's:
origin at the centre of the black square, x right and y up as printed, z out of the face.
Depth images hold the z coordinate (not the ray length), as a Kinect's registered depth does.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from robot.transforms import make_transform
from schemas.messages import CameraImage, CameraIntrinsics
from services.perception.config import DepthConfig, DetectorConfig
from services.perception.errors import BadImageError

log = logging.getLogger(__name__)

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_JPEG_MAGIC = b"\xff\xd8"
_JPEG_END = b"\xff\xd9"
_VALID_DISTORTION_LENGTHS = {0, 4, 5, 8, 12, 14}
_CORNER_REFINE = {
    "none": cv2.aruco.CORNER_REFINE_NONE,
    "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
    "contour": cv2.aruco.CORNER_REFINE_CONTOUR,
    "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG,
}


# --------------------------------------------------------------------------- decoding


@dataclass(frozen=True)
class Frame:
    """A decoded, checked frame.

    ``gray``: ``(H, W)`` uint8. ``depth_m``: ``(H, W)`` float32 z in metres, NaN where invalid,
    or ``None``. ``camera_matrix``: ``(3, 3)``; ``distortion``: ``(D,)`` OpenCV order.
    ``depth_problem``: why a depth image that came with the frame is not used (the frame is
    still usable, with PnP only).
    """

    gray: np.ndarray
    depth_m: np.ndarray | None
    camera_matrix: np.ndarray
    distortion: np.ndarray
    depth_problem: BadImageError | None = None


def _check_container(encoding: str, data: bytes, *, what: str) -> None:
    """Reject payloads that are empty, not of the claimed format, or truncated (libjpeg decodes
    a truncated JPEG into a half-grey image without an error, so check the end marker)."""
    if not data:
        raise BadImageError(f"empty_{what}", f"the {what} image has no bytes")
    if encoding == "png":
        if not data.startswith(_PNG_MAGIC):
            raise BadImageError(f"undecodable_{what}", f"the {what} image is not a PNG")
        if b"IEND" not in data[-16:]:
            raise BadImageError(f"undecodable_{what}", f"the {what} PNG is truncated (no IEND chunk)")
    elif encoding == "jpeg":
        if not data.startswith(_JPEG_MAGIC):
            raise BadImageError(f"undecodable_{what}", f"the {what} image is not a JPEG")
        if not data.rstrip(b"\x00").endswith(_JPEG_END):
            raise BadImageError(f"undecodable_{what}", f"the {what} JPEG is truncated (no end-of-image marker)")
    else:
        raise BadImageError(f"undecodable_{what}", f"unknown {what} encoding {encoding!r}")


def _decode(data: bytes, flags: int, *, what: str) -> np.ndarray:
    try:
        image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    except cv2.error as exc:
        raise BadImageError(f"undecodable_{what}", f"OpenCV cannot decode the {what} image: {exc.msg}") from None
    if image is None or image.size == 0:
        raise BadImageError(f"undecodable_{what}", f"OpenCV cannot decode the {what} image")
    return image


def check_intrinsics(intrinsics: CameraIntrinsics, *, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """``(camera_matrix (3, 3), distortion (D,))`` if the intrinsics fit an image of this size."""
    values = [intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, *intrinsics.distortion]
    if not all(np.isfinite(values)):
        raise BadImageError("bad_intrinsics", "the intrinsics hold a non-finite number")
    if (intrinsics.width, intrinsics.height) != (width, height):
        raise BadImageError(
            "bad_intrinsics",
            f"intrinsics are for {intrinsics.width}x{intrinsics.height} but the image is {width}x{height}",
        )
    if not (0.0 <= intrinsics.cx <= width and 0.0 <= intrinsics.cy <= height):
        raise BadImageError("bad_intrinsics", f"principal point ({intrinsics.cx}, {intrinsics.cy}) is outside the image")
    ratio = intrinsics.fx / intrinsics.fy
    if not 0.5 <= ratio <= 2.0:
        raise BadImageError("bad_intrinsics", f"fx/fy = {ratio:.3f} is not a camera's (expected near 1)")
    if len(intrinsics.distortion) not in _VALID_DISTORTION_LENGTHS:
        raise BadImageError("bad_intrinsics", f"{len(intrinsics.distortion)} distortion coefficients (OpenCV takes 4, 5, 8, 12 or 14)")
    camera_matrix = np.array(
        [[intrinsics.fx, 0.0, intrinsics.cx], [0.0, intrinsics.fy, intrinsics.cy], [0.0, 0.0, 1.0]], dtype=float
    )
    return camera_matrix, np.asarray(intrinsics.distortion, dtype=float)


def decode_depth(data: bytes, *, scale_m: float, shape: tuple[int, int], cfg: DepthConfig) -> np.ndarray:
    """``(H, W)`` float32 depth in metres from a 16-bit PNG; NaN where 0 or out of range."""
    _check_container("png", data, what="depth")
    raw = _decode(data, cv2.IMREAD_UNCHANGED, what="depth")
    if raw.dtype != np.uint16 or raw.ndim != 2:
        raise BadImageError("undecodable_depth", f"the depth PNG is {raw.dtype} with shape {raw.shape}, not 16-bit single channel")
    if raw.shape != shape:
        raise BadImageError("depth_size_mismatch", f"depth is {raw.shape[1]}x{raw.shape[0]}, colour is {shape[1]}x{shape[0]}")
    depth = raw.astype(np.float32) * np.float32(scale_m)
    invalid = (raw == 0) | (depth < cfg.min_depth_m) | (depth > cfg.max_depth_m)
    depth[invalid] = np.nan
    return depth


def decode_frame(image: CameraImage, *, depth_cfg: DepthConfig) -> Frame:
    """Decode and check one :class:`CameraImage`. Raises :class:`BadImageError` when the colour
    image or the intrinsics are unusable; a bad depth image only drops depth (``depth_problem``)."""
    _check_container(image.color_encoding, image.color, what="color")
    gray = _decode(image.color, cv2.IMREAD_GRAYSCALE, what="color")
    height, width = gray.shape
    camera_matrix, distortion = check_intrinsics(image.intrinsics, width=width, height=height)
    depth_m = None
    problem = None
    if depth_cfg.enabled and image.depth is not None:
        try:
            if image.depth_encoding != "png16":
                raise BadImageError("undecodable_depth", f"unknown depth encoding {image.depth_encoding!r}")
            depth_m = decode_depth(image.depth, scale_m=image.depth_scale_m, shape=gray.shape, cfg=depth_cfg)
        except BadImageError as exc:
            problem = exc
    return Frame(gray=gray, depth_m=depth_m, camera_matrix=camera_matrix, distortion=distortion, depth_problem=problem)


# --------------------------------------------------------------------------- detection


@dataclass(frozen=True)
class DetectedMarker:
    """One marker found in the image: its id and its 4 corners ``(4, 2)`` in pixels, in
    ArUco order (top-left, top-right, bottom-right, bottom-left of the printed marker), and the
    corners' noise when the edge fit measured it."""

    marker_id: int
    corners_px: np.ndarray
    corner_sigma_px: float | None = None


def _sample(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Bilinear samples of a ``(H, W)`` image at ``(..., 2)`` pixel positions (x, y)."""
    flat = points.reshape(-1, 1, 2).astype(np.float32)
    values = cv2.remap(image, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(points.shape[:-1]).astype(float)


def linear_light(gray: np.ndarray, gamma: float) -> np.ndarray:
    """``(H, W)`` float32 linear intensity in [0, 255] of a gamma-encoded ``(H, W)`` uint8 image."""
    lut = (255.0 * (np.arange(256) / 255.0) ** gamma).astype(np.float32)
    return lut[gray]


def refine_corners_by_edges(
    image: np.ndarray, corners_px: np.ndarray, *, samples_per_edge: int = 16, half_width_px: float = 2.5, iterations: int = 2
) -> tuple[np.ndarray, float | None]:
    """Sub-pixel corners ``(4, 2)`` from straight-line fits to the marker's four outer edges.

    ``image``: ``(H, W)`` float32 in *linear* light (:func:`linear_light`): blur and pixel
    integration are symmetric there, so along each edge the profile across it crosses half-way
    between its dark (marker) and bright (margin) levels exactly at the edge. (In the gamma-
    encoded image the half-way point lies in the black, and markers look a few per cent small.)
    A corner-window refinement on a small marker is biased too (OpenCV's, measured 0.3 px). Each edge's points get
    a total-least-squares line; adjacent lines intersect at the corners.

    Returns ``(corners (4, 2), corner_sigma_px)``: the corner noise predicted from the edge
    points' scatter about their lines (a line fitted to n points spread over 70 % of an edge,
    extrapolated to its end, has sigma about ``sqrt(7.1 / n)`` times the points'); the input
    corners and ``None`` when an edge is too weak to fit.
    """
    original = corners_px.astype(float)
    corners = original.copy()
    min_contrast = 0.08 * float(image.max())  # a profile flatter than this crosses no edge
    ts = np.linspace(0.15, 0.85, samples_per_edge)
    offsets = np.linspace(-half_width_px, half_width_px, int(round(half_width_px * 8)) + 1)
    step = offsets[1] - offsets[0]
    centre = corners.mean(axis=0)
    sigma = None
    for _ in range(iterations):
        starts, ends = corners, np.roll(corners, -1, axis=0)  # edge i: corner i -> i+1
        direction = ends - starts
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
        normal = np.column_stack([direction[:, 1], -direction[:, 0]])
        outward = np.einsum("ij,ij->i", normal, starts - centre) >= 0
        normal[~outward] *= -1.0  # (4, 2), pointing out of the marker
        base = starts[:, None, :] + ts[None, :, None] * (ends - starts)[:, None, :]  # (4, S, 2)
        grid = base[:, :, None, :] + offsets[None, None, :, None] * normal[:, None, None, :]  # (4, S, P, 2)
        profile = _sample(image, grid)  # (4, S, P), inside -> outside
        low, high = profile.min(axis=2), profile.max(axis=2)
        level = (low + high) / 2.0
        above = profile >= level[..., None]
        rising = above[..., 1:] & ~above[..., :-1]
        valid = ((high - low) > min_contrast) & rising.any(axis=2)  # (4, S)
        if (valid.sum(axis=1) < 4).any():
            return original, None
        idx = np.argmax(rising, axis=2)  # first dark -> bright crossing
        p0 = np.take_along_axis(profile, idx[..., None], axis=2)[..., 0]
        p1 = np.take_along_axis(profile, idx[..., None] + 1, axis=2)[..., 0]
        along = offsets[idx] + (level - p0) / np.maximum(p1 - p0, 1e-9) * step
        points = base + along[..., None] * normal[:, None, :]  # (4, S, 2)
        lines = np.empty((4, 3))
        sigmas = np.empty(4)
        for i in range(4):
            edge_points = points[i][valid[i]]
            mean = edge_points.mean(axis=0)
            _, _, vt = np.linalg.svd(edge_points - mean)
            lines[i] = [vt[1, 0], vt[1, 1], -vt[1] @ mean]
            scatter = (edge_points - mean) @ vt[1]
            n = len(edge_points)
            sigmas[i] = np.sqrt((scatter**2).sum() / max(n - 2, 1)) * np.sqrt(7.1 / n)
        # corner i is where edge i-1 (corner i-1 -> i) meets edge i (corner i -> i+1)
        meet = np.cross(np.roll(lines, 1, axis=0), lines)
        if (np.abs(meet[:, 2]) < 1e-9).any():
            return original, None
        new = meet[:, :2] / meet[:, 2:3]
        if np.abs(new - original).max() > 3.0:  # a fit that wanders off: keep the detector's
            return original, None
        corners = new
        sigma = float(np.sqrt(np.mean(sigmas**2)))
    return corners, sigma


class MarkerDetector:
    """``cv2.aruco.ArucoDetector`` configured from :class:`DetectorConfig`."""

    def __init__(self, cfg: DetectorConfig) -> None:
        if cfg.opencv_threads:
            cv2.setNumThreads(cfg.opencv_threads)
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, cfg.dictionary))
        params = cv2.aruco.DetectorParameters()
        self._refine_edges = cfg.corner_refinement == "edges"
        self._gamma = cfg.image_gamma
        params.cornerRefinementMethod = _CORNER_REFINE["none" if self._refine_edges else cfg.corner_refinement]
        params.minMarkerPerimeterRate = cfg.min_marker_perimeter_rate / cfg.upsample
        params.perspectiveRemovePixelPerCell = cfg.bits_pixels_per_cell
        params.perspectiveRemoveIgnoredMarginPerCell = cfg.bits_ignored_margin_per_cell
        params.adaptiveThreshWinSizeMin = cfg.threshold_window_min_px
        params.adaptiveThreshWinSizeMax = cfg.threshold_window_max_px
        params.adaptiveThreshWinSizeStep = cfg.threshold_window_step_px
        params.errorCorrectionRate = cfg.error_correction_rate
        self._upsample = cfg.upsample
        self._detector = cv2.aruco.ArucoDetector(dictionary, params)
        # The AprilTag quad fit reports corners in pixel-edge coordinates (a pixel's centre at
        # +0.5); PnP and the rest of OpenCV put pixel centres at integers.
        self._offset_px = 0.5 if cfg.corner_refinement == "apriltag" else 0.0

    def detect(self, gray: np.ndarray) -> list[DetectedMarker]:
        """Markers in a ``(H, W)`` uint8 image, sorted by id (then by position, for repeats)."""
        search = gray
        if self._upsample > 1:
            search = cv2.resize(gray, None, fx=self._upsample, fy=self._upsample, interpolation=cv2.INTER_LINEAR)
        corners, ids, _rejected = self._detector.detectMarkers(search)
        if ids is None:
            return []
        linear = linear_light(gray, self._gamma) if self._refine_edges else None
        found = []
        for marker_id, quad in zip(ids.ravel(), corners):
            quad = quad.reshape(4, 2).astype(float) - self._offset_px
            if self._upsample > 1:  # back to this image's pixels (centres at integers in both)
                quad = (quad + 0.5) / self._upsample - 0.5
            sigma = None
            if self._refine_edges:
                quad, sigma = refine_corners_by_edges(linear, quad)
            found.append(DetectedMarker(int(marker_id), quad, sigma))
        return sorted(found, key=lambda m: (m.marker_id, float(m.corners_px[:, 0].sum()), float(m.corners_px[:, 1].sum())))


# --------------------------------------------------------------------------- pose


@dataclass(frozen=True)
class MarkerPose:
    """A marker's estimated pose.

    ``camera_from_marker``: ``(4, 4)``. ``reprojection_error_px``: RMS over the 4 corners of the
    chosen PnP solution. ``depth_used``: the plane fit replaced the normal and the position.
    ``depth_inlier_fraction``: of the sampled depth pixels (0 without depth). ``quality`` in
    (0, 1]: used to weight markers and as the base of the published confidence.
    ``depth_status``: ``used``, or why the depth was not: ``no_depth``, ``few_points``,
    ``no_plane``, ``few_inliers``, ``normal_mismatch``, ``position_mismatch`` (depth and PnP
    disagree on the distance: a wrong marker size or wrong intrinsics look like this),
    ``reprojection``.
    """

    marker_id: int
    camera_from_marker: np.ndarray
    reprojection_error_px: float
    depth_used: bool
    depth_inlier_fraction: float
    quality: float
    depth_status: str = "used"


def marker_object_points(side_m: float) -> np.ndarray:
    """``(4, 3)`` corners of a square marker in its own frame, in ArUco corner order."""
    h = side_m / 2.0
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]], dtype=float)


def _normalized(points_px: np.ndarray, camera_matrix: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """``(N, 2)`` pixels -> ``(N, 2)`` normalised image coordinates (undistorted)."""
    pts = np.ascontiguousarray(points_px, dtype=float).reshape(-1, 1, 2)
    if distortion.size and np.any(distortion):
        return cv2.undistortPoints(pts, camera_matrix, distortion).reshape(-1, 2)
    fx, fy, cx, cy = camera_matrix[0, 0], camera_matrix[1, 1], camera_matrix[0, 2], camera_matrix[1, 2]
    pts = pts.reshape(-1, 2)
    return np.column_stack([(pts[:, 0] - cx) / fx, (pts[:, 1] - cy) / fy])


def _quad_centre(corners_n: np.ndarray) -> np.ndarray:
    """Image of the square's centre: the intersection of the quad's diagonals (perspective keeps
    incidence), from ``(4, 2)`` normalised corners."""
    p0, p1, p2, p3 = (np.append(c, 1.0) for c in corners_n)
    centre = np.cross(np.cross(p0, p2), np.cross(p1, p3))
    if abs(centre[2]) < 1e-12:
        return corners_n.mean(axis=0)
    return centre[:2] / centre[2]


def _solve_ippe(
    corners_px: np.ndarray, side_m: float, camera_matrix: np.ndarray, distortion: np.ndarray
) -> list[tuple[np.ndarray, float]]:
    """Both IPPE square solutions as ``[(camera_from_marker (4, 4), rms_px)]``, best first."""
    try:
        count, rvecs, tvecs, errors = cv2.solvePnPGeneric(
            marker_object_points(side_m),
            np.ascontiguousarray(corners_px, dtype=float),
            camera_matrix,
            distortion,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
    except cv2.error:
        return []
    out = []
    for i in range(int(count)):
        rotation, _ = cv2.Rodrigues(rvecs[i])
        tvec = np.asarray(tvecs[i], dtype=float).ravel()
        if tvec[2] <= 0 or not np.all(np.isfinite(tvec)):
            continue
        out.append((make_transform(rotation, tvec), float(np.ravel(errors)[i])))
    return sorted(out, key=lambda s: s[1])


def _depth_points(
    depth_m: np.ndarray,
    corners_px: np.ndarray,
    camera_matrix: np.ndarray,
    distortion: np.ndarray,
    cfg: DepthConfig,
) -> np.ndarray:
    """``(N, 3)`` camera-frame points of the valid depth pixels inside the marker's shrunk quad."""
    centre = corners_px.mean(axis=0)
    quad = centre + cfg.inner_fraction * (corners_px - centre)
    height, width = depth_m.shape
    x0, y0 = np.floor(quad.min(axis=0)).astype(int)
    x1, y1 = np.ceil(quad.max(axis=0)).astype(int) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if x1 <= x0 or y1 <= y0:
        return np.empty((0, 3))
    mask = np.zeros((y1 - y0, x1 - x0), dtype=np.uint8)
    cv2.fillConvexPoly(mask, np.round((quad - [x0, y0]) * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    roi = depth_m[y0:y1, x0:x1]
    vs, us = np.nonzero((mask > 0) & np.isfinite(roi))
    if us.size > cfg.max_points:
        keep = np.linspace(0, us.size - 1, cfg.max_points).round().astype(int)
        us, vs = us[keep], vs[keep]
    z = roi[vs, us].astype(float)
    pixels = np.column_stack([us + x0, vs + y0]).astype(float)
    xy = _normalized(pixels, camera_matrix, distortion)
    return np.column_stack([xy * z[:, None], z])


def fit_plane_ransac(
    points: np.ndarray, *, threshold_m: float, iterations: int, rng: np.random.Generator
) -> tuple[np.ndarray, float, np.ndarray] | None:
    """Robust plane through ``(N, 3)`` points: RANSAC on 3-point hypotheses, then two rounds of
    least squares on the inliers. Returns ``(unit normal (3,), offset d with n.x = d, inlier
    mask (N,))`` or ``None`` when no hypothesis is usable."""
    n = len(points)
    if n < 3:
        return None
    samples = rng.integers(0, n, size=(iterations, 3))  # repeats give a zero normal, dropped below
    a, b, c = points[samples[:, 0]], points[samples[:, 1]], points[samples[:, 2]]
    normals = np.cross(b - a, c - a)
    lengths = np.linalg.norm(normals, axis=1)
    ok = lengths > 1e-12
    if not np.any(ok):
        return None
    normals = normals[ok] / lengths[ok, None]
    offsets = np.einsum("ij,ij->i", normals, a[ok])
    residuals = np.abs(points @ normals.T - offsets[None, :])
    counts = (residuals < threshold_m).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = residuals[:, best] < threshold_m
    normal = normals[best]
    offset = float(offsets[best])
    for _ in range(2):
        if inliers.sum() < 3:
            break
        centroid = points[inliers].mean(axis=0)
        _, _, vt = np.linalg.svd(points[inliers] - centroid, full_matrices=False)
        normal = vt[2]
        offset = float(normal @ centroid)
        inliers = np.abs(points @ normal - offset) < threshold_m
    return normal, offset, inliers


def _quality(reprojection_error_px: float, perimeter_px: float, depth_fraction: float, depth_used: bool) -> float:
    """Heuristic quality in (0, 1]: sharp corners, a large marker, depth agreeing with it."""
    q_reprojection = 1.0 / (1.0 + (reprojection_error_px / 0.5) ** 2)
    q_size = min(1.0, perimeter_px / 120.0)
    q_depth = depth_fraction if depth_used else 0.5
    return float(max(q_reprojection * q_size * q_depth, 1e-6))


def estimate_marker_pose(
    marker: DetectedMarker,
    *,
    side_m: float,
    frame: Frame,
    detector_cfg: DetectorConfig,
    depth_cfg: DepthConfig,
    rng: np.random.Generator,
) -> MarkerPose | None:
    """The marker's ``camera_from_marker``, or ``None`` when PnP finds no acceptable solution.

    Without usable depth: the IPPE solution with the smaller reprojection error. With depth:
    the plane fitted to the marker's depth pixels gives the z axis (oriented towards the
    camera) and, intersected with the ray through the quad's centre, the position; the IPPE
    solution whose normal is nearer the plane's (which resolves IPPE's two-fold ambiguity)
    gives the in-plane x axis, projected onto the plane (ar_track_alvar's Kinect method). With
    ``joint_refinement`` that pose then starts a maximum-likelihood fit of corners and depth
    points together (:func:`refine_pose_jointly`). Depth that does not look like the marker's
    plane (few inliers, a normal far from both IPPE solutions, a centre far from PnP's: an
    occluder, a hole) is ignored and the PnP pose kept.
    """
    solutions = [
        s for s in _solve_ippe(marker.corners_px, side_m, frame.camera_matrix, frame.distortion)
        if s[1] <= detector_cfg.max_reprojection_error_px
    ]
    if not solutions:
        return None
    perimeter_px = float(np.linalg.norm(np.roll(marker.corners_px, -1, axis=0) - marker.corners_px, axis=1).sum())
    best, best_error = solutions[0]

    def pnp_only(status: str, fraction: float = 0.0) -> MarkerPose:
        quality = _quality(best_error, perimeter_px, 0.0, False)
        return MarkerPose(marker.marker_id, best, best_error, False, fraction, quality, status)

    if frame.depth_m is None:
        return pnp_only("no_depth")
    points = _depth_points(frame.depth_m, marker.corners_px, frame.camera_matrix, frame.distortion, depth_cfg)
    if len(points) < depth_cfg.min_points:
        return pnp_only("few_points")
    plane = fit_plane_ransac(points, threshold_m=depth_cfg.inlier_threshold_m, iterations=depth_cfg.ransac_iterations, rng=rng)
    if plane is None:
        return pnp_only("no_plane")
    normal, offset, inliers = plane
    fraction = float(inliers.mean())
    if normal @ points[inliers].mean(axis=0) > 0:  # the marker's z axis faces the camera
        normal, offset = -normal, -offset

    corners_n = _normalized(marker.corners_px, frame.camera_matrix, frame.distortion)
    ray = np.append(_quad_centre(corners_n), 1.0)
    denominator = float(normal @ ray)
    angles_deg = [float(np.degrees(np.arccos(np.clip(normal @ s[0][:3, 2], -1.0, 1.0)))) for s in solutions]
    chosen = int(np.argmin(angles_deg))
    pnp_pose = solutions[chosen][0]
    if fraction < depth_cfg.min_inlier_fraction:
        return pnp_only("few_inliers", fraction)
    if abs(denominator) < 1e-6 or angles_deg[chosen] > depth_cfg.max_normal_disagreement_deg:
        return pnp_only("normal_mismatch", fraction)
    position = ray * (offset / denominator)
    if position[2] <= 0 or np.linalg.norm(position - pnp_pose[:3, 3]) > depth_cfg.max_pnp_disagreement_m:
        return pnp_only("position_mismatch", fraction)

    x_axis = pnp_pose[:3, 0] - (pnp_pose[:3, 0] @ normal) * normal
    x_axis /= np.linalg.norm(x_axis)
    fused = make_transform(np.column_stack([x_axis, np.cross(normal, x_axis), normal]), position)
    if depth_cfg.joint_refinement:
        inlier_points = points[inliers]
        ray_cos = np.abs(inlier_points @ normal) / np.linalg.norm(inlier_points, axis=1)
        fused = refine_pose_jointly(
            fused,
            object_points=marker_object_points(side_m),
            corners_n=corners_n,
            focal_px=np.array([frame.camera_matrix[0, 0], frame.camera_matrix[1, 1]]),
            points=inlier_points,
            point_sigma_m=np.maximum(depth_sigma_m(inlier_points[:, 2], depth_cfg) * ray_cos, 1e-5),
            corner_sigma_px=max(marker.corner_sigma_px or depth_cfg.corner_sigma_px, depth_cfg.min_corner_sigma_px),
        )
    error = reprojection_rms_px(fused, side_m=side_m, corners_n=corners_n, camera_matrix=frame.camera_matrix)
    if error > detector_cfg.max_reprojection_error_px:
        return pnp_only("reprojection", fraction)
    return MarkerPose(marker.marker_id, fused, error, True, fraction, _quality(error, perimeter_px, fraction, True))


def depth_sigma_m(z_m: np.ndarray, cfg: DepthConfig) -> np.ndarray:
    """Standard deviation ``(N,)`` of depth readings at ``z_m``: the sensor's axial noise
    model plus the quantisation step's uniform noise (1 mm / sqrt(12))."""
    axial = cfg.noise_at_0_4m_m + cfg.noise_quadratic_m_per_m2 * (z_m - 0.4) ** 2
    return np.sqrt(axial**2 + cfg.quantization_m**2 / 12.0)


def reprojection_rms_px(
    camera_from_marker: np.ndarray, *, side_m: float, corners_n: np.ndarray, camera_matrix: np.ndarray
) -> float:
    """RMS corner reprojection error in pixels, against ``(4, 2)`` normalised corners."""
    cam = marker_object_points(side_m) @ camera_from_marker[:3, :3].T + camera_from_marker[:3, 3]
    proj = cam[:, :2] / cam[:, 2:3]
    focal = np.array([camera_matrix[0, 0], camera_matrix[1, 1]])
    return float(np.sqrt((((proj - corners_n) * focal) ** 2).sum(axis=1).mean()))


def _rotation_from_vector(v: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of a rotation vector ``(3,)`` (radians)."""
    return cv2.Rodrigues(v)[0]


def refine_pose_jointly(
    camera_from_marker: np.ndarray,
    *,
    object_points: np.ndarray,
    corners_n: np.ndarray,
    focal_px: np.ndarray,
    points: np.ndarray,
    point_sigma_m: np.ndarray,
    corner_sigma_px: float,
    iterations: int = 5,
) -> np.ndarray:
    """Maximum-likelihood pose from both sensors: Gauss-Newton on the 6-DoF pose minimising
    the corners' reprojection errors ``(4, 2)`` (sigma ``corner_sigma_px``) together with the
    depth points' ``(M, 3)`` distances to the marker's plane (sigma ``point_sigma_m`` each).

    The corners fix the in-plane rotation and the scale; the depth points fix the plane (its
    normal and distance) wherever they are the better-measured of the two.
    """
    rotation0 = camera_from_marker[:3, :3]
    translation0 = camera_from_marker[:3, 3]
    # The weighted plane residuals sum_i w_i (n.(p_i - t))^2 equal n^T S n + W (n.(c - t))^2
    # with the weighted centroid c and scatter S: four residuals carry all M points exactly.
    weights = 1.0 / np.square(point_sigma_m)
    total = float(weights.sum())
    centroid = (weights[:, None] * points).sum(axis=0) / total
    centred = points - centroid
    scatter = (weights[:, None] * centred).T @ centred
    eigenvalues, eigenvectors = np.linalg.eigh(scatter)
    plane_rows = np.sqrt(np.maximum(eigenvalues, 0.0))[:, None] * eigenvectors.T  # (3, 3)
    sqrt_total = np.sqrt(total)

    def residuals(x: np.ndarray) -> np.ndarray:
        rotation = _rotation_from_vector(x[:3]) @ rotation0
        translation = translation0 + x[3:]
        cam = object_points @ rotation.T + translation
        proj = cam[:, :2] / cam[:, 2:3]
        r_corners = ((proj - corners_n) * focal_px / corner_sigma_px).ravel()
        normal = rotation[:, 2]
        r_plane = np.append(plane_rows @ normal, sqrt_total * (normal @ (centroid - translation)))
        return np.concatenate([r_corners, r_plane])

    x = np.zeros(6)
    steps = np.array([1e-6, 1e-6, 1e-6, 1e-7, 1e-7, 1e-7])
    for _ in range(iterations):
        r = residuals(x)
        jacobian = np.empty((r.size, 6))
        for j in range(6):
            dx = np.zeros(6)
            dx[j] = steps[j]
            jacobian[:, j] = (residuals(x + dx) - r) / steps[j]
        normal_matrix = jacobian.T @ jacobian
        try:
            delta = np.linalg.solve(normal_matrix + 1e-9 * np.trace(normal_matrix) * np.eye(6), -jacobian.T @ r)
        except np.linalg.LinAlgError:
            break
        x += delta
        if np.abs(delta).max() < 1e-6:  # 1 urad, 1 um
            break
    if not np.all(np.isfinite(x)):
        return camera_from_marker
    return make_transform(_rotation_from_vector(x[:3]) @ rotation0, translation0 + x[3:])
