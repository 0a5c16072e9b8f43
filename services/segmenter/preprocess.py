"""Demonstration preprocessing for segmentation (docs/algorithms.md section 2). Pure numpy.

Per arm the stream is 8-D: position (3, m, torso frame) + quaternion (4, x y z w) + gripper
opening (1, m), resampled to 10 Hz. The pipeline for one demonstration::

    streams = split_arm_streams(stamps_ns, left, right, active_arm)   # forced breaks
    each stream: clean_stream = resample_stream (quaternion continuity) -> smooth_stream -> idle_mask
    features = segmentation_features(stream, reference)               # (T, 7): position, rotation vector, gripper
    projection = feature_projection(features of the arm's streams)    # the rotation components that move
    normaliser = fit_normaliser(features of every stream of one arm)  # pooled over demos
    segment normaliser.apply(features) for every stream of that arm

`preprocess_demonstrations` runs all of it for a list of demonstrations. The features only
decide where segments are: the DMPs are fitted on the demonstration's samples.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from robot.transforms import quaternion_angles_rad
from services.segmenter.config import PreprocessConfig
from services.segmenter.errors import InputDataError

logger = logging.getLogger(__name__)

STREAM_DIM = 8
QUAT = slice(3, 7)


POSITION = slice(0, 3)
#: channels of a rotation-vector feature sequence: position (0:3), rotation vector (3:6), gripper (6)
ROTATION = slice(3, 6)


@dataclass(frozen=True)
class ArmStream:
    """One contiguous stretch of one arm: values (T, 8) at rate_hz, stamps_ns (T,);
    ``reference`` (8,): that arm's sample at the demonstration's first sample (its orientation is
    the reference of the rotation-vector features), None when not known."""

    arm: str
    demo: int
    stamps_ns: np.ndarray
    values: np.ndarray
    reference: np.ndarray | None = None


@dataclass(frozen=True)
class Normaliser:
    """y_norm = (y @ projection - mean) / scale per dim, y (T, D_in) -> (T, D_out); scale makes
    first-difference variance 1 (or shares it within groups, :func:`fit_normaliser`).
    ``projection`` (D_in, D_out), None: the identity (it keeps the rotation components that move,
    :func:`rotation_basis`)."""

    mean: np.ndarray
    scale: np.ndarray
    projection: np.ndarray | None = None

    def project(self, values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, float)
        return v if self.projection is None else v @ self.projection

    def apply(self, values: np.ndarray) -> np.ndarray:
        return (self.project(values) - self.mean) / self.scale

    def invert(self, values: np.ndarray) -> np.ndarray:
        """Back to the projected features (T, D_out) in their units."""
        return np.asarray(values, float) * self.scale + self.mean

    def to_dict(self) -> dict:
        out: dict = {"mean": self.mean.tolist(), "scale": self.scale.tolist()}
        if self.projection is not None:
            out["projection"] = self.projection.tolist()
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "Normaliser":
        projection = d.get("projection")
        return cls(mean=np.asarray(d["mean"], float), scale=np.asarray(d["scale"], float),
                   projection=None if projection is None else np.asarray(projection, float))


def _check(values: np.ndarray, name: str, dim: int | None = None) -> np.ndarray:
    a = np.asarray(values, float)
    if a.ndim != 2 or (dim is not None and a.shape[1] != dim):
        raise InputDataError(f"{name} must be (T, {dim or 'D'}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputDataError(f"{name} contains NaN or inf")
    return a


def quaternion_continuity(quats: np.ndarray) -> np.ndarray:
    """Flip q_t to -q_t whenever that is closer to q_{t-1}: (T, 4) -> (T, 4)."""
    q = _check(quats, "quaternions", 4).copy()
    for t in range(1, q.shape[0]):
        if np.dot(q[t], q[t - 1]) < 0.0:
            q[t] = -q[t]
    return q


def resample_stream(stamps_ns: np.ndarray, values: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Linear interpolation of (T, D) samples onto a uniform grid at rate_hz from the first stamp.

    Quaternion columns (3:7 of an 8-D stream) are sign-aligned first and renormalised after.
    Returns (stamps_ns (T',), values (T', D)).
    """
    st = np.asarray(stamps_ns, np.int64)
    v = _check(values, "values")
    if st.shape[0] != v.shape[0]:
        raise InputDataError(f"{st.shape[0]} stamps for {v.shape[0]} samples")
    if st.shape[0] == 0:
        return st, v
    if np.any(np.diff(st) <= 0):
        raise InputDataError("stamps must be strictly increasing")
    if v.shape[1] == STREAM_DIM:
        v = v.copy()
        v[:, QUAT] = quaternion_continuity(v[:, QUAT])
    step_ns = int(round(1e9 / rate_hz))
    grid = np.arange(st[0], st[-1] + 1, step_ns, dtype=np.int64)
    out = np.column_stack([np.interp(grid, st, v[:, d]) for d in range(v.shape[1])])
    if v.shape[1] == STREAM_DIM:
        n = np.linalg.norm(out[:, QUAT], axis=1, keepdims=True)
        out[:, QUAT] = out[:, QUAT] / np.maximum(n, 1e-12)
    return grid, out


def smooth_stream(values: np.ndarray, sigma_samples: float) -> np.ndarray:
    """Gaussian smoothing along time of a (T, D) stream (edges held); quaternion columns of an
    8-D stream are renormalised after. ``sigma_samples`` <= 0 returns the input."""
    v = _check(values, "values")
    if sigma_samples <= 0 or v.shape[0] < 2:
        return v
    from scipy.ndimage import gaussian_filter1d

    out = gaussian_filter1d(v, sigma=sigma_samples, axis=0, mode="nearest")
    if v.shape[1] == STREAM_DIM:
        n = np.linalg.norm(out[:, QUAT], axis=1, keepdims=True)
        out[:, QUAT] = out[:, QUAT] / np.maximum(n, 1e-12)
    return out


def rotation_vectors_rad(quats: np.ndarray, reference_quat: np.ndarray) -> np.ndarray:
    """(T, 3) rotation vectors (rad, torso frame) of ``torso_from_tool(t) torso_from_tool(ref)^-1``
    for quaternions (T, 4) (x y z w) and a reference (4,), unwrapped along time.

    Either sign of any quaternion gives the same result. The log map's angle lies in [0, pi];
    unwrapped, each vector is the one of {axis (angle + 2 pi k)} nearest the previous one, so a
    turn about one axis is one continuous channel however far it goes (a screw turned four times
    reads 8 pi, not a saw tooth). A turn of exactly pi keeps the previous vector's axis sign.
    """
    from scipy.spatial.transform import Rotation

    q = _check(quats, "quaternions", 4)
    ref = np.asarray(reference_quat, float).reshape(4)
    if q.shape[0] == 0:
        return np.zeros((0, 3))
    if not np.all(np.isfinite(ref)) or np.linalg.norm(ref) < 1e-12:
        raise InputDataError("the reference orientation must be a finite, nonzero quaternion")
    raw = (Rotation.from_quat(q) * Rotation.from_quat(ref).inv()).as_rotvec()
    out = raw.copy()
    two_pi = 2.0 * np.pi
    for t in range(1, q.shape[0]):
        prev = out[t - 1]
        angle = float(np.linalg.norm(raw[t]))
        if angle > 1e-9:
            axis = raw[t] / angle
        elif np.linalg.norm(prev) > 1e-9:
            axis = prev / np.linalg.norm(prev)
        else:
            continue
        k = np.round((float(prev @ axis) - angle) / two_pi)
        out[t] = axis * (angle + two_pi * k)
    return out


def segmentation_features(values: np.ndarray, reference: np.ndarray | None,
                          settings: PreprocessConfig = PreprocessConfig()) -> np.ndarray:
    """What the BP-AR-HMM sees of a cleaned 8-D stream (T, 8).

    ``settings.orientation == "rotation_vector"``: (T, 7) position (m), the rotation vector (rad,
    torso frame, :func:`rotation_vectors_rad`) from ``reference``'s orientation (the arm at the
    demonstration's start; the stream's first sample when None), gripper (m). ``"quaternion"``:
    the stream itself (T, 8).
    """
    v = _check(values, "values", STREAM_DIM)
    if settings.orientation == "quaternion":
        return v
    ref = v[0, QUAT] if reference is None or v.shape[0] == 0 else np.asarray(reference, float)[QUAT]
    if v.shape[0] == 0:
        return np.zeros((0, 7))
    return np.column_stack([v[:, POSITION], rotation_vectors_rad(v[:, QUAT], ref), v[:, 7]])


def idle_mask(values: np.ndarray, settings: PreprocessConfig = PreprocessConfig()) -> np.ndarray:
    """(T,) True for steps to keep: idle runs (hand still, not turning, gripper still) of
    idle_min_s or longer are dropped."""
    v = _check(values, "values", STREAM_DIM)
    T = v.shape[0]
    keep = np.ones(T, bool)
    if T < 2:
        return keep
    dt = 1.0 / settings.rate_hz
    speed = np.linalg.norm(np.diff(v[:, :3], axis=0), axis=1) / dt
    grip = np.abs(np.diff(v[:, 7])) / dt
    turn = quaternion_angles_rad(v[:-1, 3:7], v[1:, 3:7]) / dt
    idle = np.concatenate([[False], (speed < settings.idle_speed_m_s) & (grip < settings.idle_gripper_m_s)
                           & (turn < settings.idle_angular_rad_s)])
    min_steps = max(1, int(round(settings.idle_min_s * settings.rate_hz)))
    t = 0
    while t < T:
        if idle[t]:
            e = t
            while e < T and idle[e]:
                e += 1
            if e - t >= min_steps:
                keep[t:e] = False
            t = e
        else:
            t += 1
    return keep


def split_arm_streams(stamps_ns: np.ndarray, left: np.ndarray, right: np.ndarray,
                      active_arm: np.ndarray, *, demo: int = 0) -> list[ArmStream]:
    """Cut a demonstration into contiguous single-arm stretches (forced breaks at arm switches).

    left/right (T, 8) both arms' streams; active_arm (T,) 'left'/'right' (or 0/1) per sample.
    """
    st = np.asarray(stamps_ns, np.int64)
    arms = np.asarray(active_arm)
    if arms.dtype.kind in "iu":
        arms = np.where(arms == 0, "left", "right")
    L = _check(left, "left", STREAM_DIM)
    R = _check(right, "right", STREAM_DIM)
    if not (st.shape[0] == L.shape[0] == R.shape[0] == arms.shape[0]):
        raise InputDataError("stamps, left, right and active_arm must have the same length")
    bad = set(np.unique(arms).tolist()) - {"left", "right"}
    if bad:
        raise InputDataError(f"active_arm values must be 'left' or 'right', got {sorted(bad)}")
    out = []
    start = 0
    for t in range(1, st.shape[0] + 1):
        if t == st.shape[0] or arms[t] != arms[start]:
            arm = str(arms[start])
            src = L if arm == "left" else R
            out.append(ArmStream(arm=arm, demo=demo, stamps_ns=st[start:t], values=src[start:t], reference=src[0].copy()))
            start = t
    return out


def clean_stream(stream: ArmStream, settings: PreprocessConfig = PreprocessConfig()) -> ArmStream:
    """Resample to rate_hz (quaternion continuity), smooth, remove idle stretches."""
    grid, v = resample_stream(stream.stamps_ns, stream.values, settings.rate_hz)
    v = smooth_stream(v, settings.smooth_sigma_samples)
    keep = idle_mask(v, settings)
    return ArmStream(arm=stream.arm, demo=stream.demo, stamps_ns=grid[keep], values=v[keep], reference=stream.reference)


def rotation_basis(rotations: list[np.ndarray], floor_rad: float) -> np.ndarray:
    """(3, k) the principal axes of rotation vectors (T_i, 3) pooled over streams whose standard
    deviation is at least ``floor_rad``, largest first (each axis signed so its largest
    component is positive). The others hold only the tracking's jitter (a top-down tool that
    only ever yaws moves its other two components by about a milliradian)."""
    r = np.vstack([_check(x, "rotation vectors", 3) for x in rotations])
    if r.shape[0] < 2:
        return np.zeros((3, 0))
    values, vectors = np.linalg.eigh(np.cov(r, rowvar=False))
    order = np.argsort(values)[::-1]
    values, vectors = values[order], vectors[:, order]
    keep = np.sqrt(np.maximum(values, 0.0)) >= floor_rad
    basis = vectors[:, keep]
    for j in range(basis.shape[1]):
        if basis[np.argmax(np.abs(basis[:, j])), j] < 0:
            basis[:, j] = -basis[:, j]
    return basis


def feature_projection(features: list[np.ndarray], settings: PreprocessConfig) -> np.ndarray | None:
    """(7, 4 + k) for rotation-vector features: position and gripper as they are, the rotation
    vector onto its k moving principal axes (:func:`rotation_basis` with
    ``settings.orientation_floor_rad``); None for quaternion features or a floor of 0."""
    if settings.orientation != "rotation_vector" or settings.orientation_floor_rad <= 0:
        return None
    basis = rotation_basis([f[:, ROTATION] for f in features], settings.orientation_floor_rad)
    k = basis.shape[1]
    out = np.zeros((7, 4 + k))
    out[POSITION, 0:3] = np.eye(3)
    out[ROTATION, 3:3 + k] = basis
    out[6, 3 + k] = 1.0
    return out


def fit_normaliser(streams: list[np.ndarray], *, shared: Sequence[tuple[Sequence[int], Sequence[int], float]] = (),
                   projection: np.ndarray | None = None) -> Normaliser:
    """Pooled over all streams (T_i, D): mean per dim, scale = std of the first differences per dim.

    ``shared``: groups ``(channels, basis, weight)`` whose channels all get the scale
    ``rms(std of the first differences of the basis channels) / weight`` instead (e.g. the
    position channels with weight 1, and the rotation channels on the position scale with
    weight ``lever_m``: a rotation of 1 rad counts as ``lever_m`` metres).
    Constant dims (zero diff variance) keep scale 1, so they stay constant (the sampler
    drops constant dims and reports them).
    """
    if not streams:
        raise InputDataError("no streams to normalise")
    arrs = [_check(s, f"stream {i}") for i, s in enumerate(streams)]
    if projection is not None:
        arrs = [a @ projection for a in arrs]
    allv = np.vstack(arrs)
    diffs = [np.diff(a, axis=0) for a in arrs if a.shape[0] > 1]
    mean = allv.mean(axis=0)
    if diffs:
        sd = np.vstack(diffs).std(axis=0)
    else:
        sd = np.ones(allv.shape[1])
    scale = np.where(sd > 1e-12, sd, 1.0)
    for channels, basis, weight in shared:
        common = float(np.sqrt(np.mean(sd[list(basis)] ** 2)))
        if common > 1e-12:
            scale[list(channels)] = common / float(weight)
    return Normaliser(mean=mean, scale=scale, projection=projection)


def normaliser_groups(settings: PreprocessConfig, dim: int) -> list[tuple[list[int], list[int], float]]:
    """The ``shared`` groups of :func:`fit_normaliser` for ``settings.normalisation`` and
    (projected) features of ``dim`` channels: none for 'first_difference'; for 'rigid_body' the
    position channels on their pooled scale and (rotation-vector features: channels 3 .. dim - 2)
    the rotation channels on it too, 1 rad counting as ``orientation_lever_m`` metres."""
    if settings.normalisation == "first_difference":
        return []
    position = [0, 1, 2]
    groups = [(position, position, 1.0)]
    if settings.orientation == "rotation_vector" and dim > 4:
        groups.append((list(range(3, dim - 1)), position, settings.orientation_lever_m))
    return groups


@dataclass(frozen=True)
class PreprocessedArm:
    """Everything segmentation needs for one arm: normalised feature sequences (T_i, D) (D = 7
    with rotation vectors, 8 with quaternions), their source streams (unnormalised 8-D samples,
    with stamps) and the normaliser used."""

    arm: str
    sequences: list[np.ndarray]
    streams: list[ArmStream]
    normaliser: Normaliser | None
    dropped: list[ArmStream] = field(default_factory=list)


def preprocess_demonstrations(demos: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]],
                              settings: PreprocessConfig = PreprocessConfig(),
                              normalisers: dict[str, Normaliser] | None = None) -> dict[str, PreprocessedArm]:
    """Full pipeline for demonstrations given as (stamps_ns, left (T, 8), right (T, 8), active_arm).

    ``normalisers`` (per arm) reuses a library's normalisation instead of fitting a new one.
    Returns one `PreprocessedArm` per arm that has data.
    """
    by_arm: dict[str, list[ArmStream]] = {}
    dropped: dict[str, list[ArmStream]] = {}
    for d, (st, left, right, active) in enumerate(demos):
        for raw in split_arm_streams(st, left, right, active, demo=d):
            s = clean_stream(raw, settings)
            if s.values.shape[0] < settings.min_stream_steps:
                dropped.setdefault(s.arm, []).append(s)
                logger.info("dropping a %d-step %s stream of demo %d", s.values.shape[0], s.arm, d)
                continue
            by_arm.setdefault(s.arm, []).append(s)
    out = {}
    for arm, streams in by_arm.items():
        features = [segmentation_features(s.values, s.reference, settings) for s in streams]
        norm = (normalisers or {}).get(arm)
        if norm is None:
            projection = feature_projection(features, settings)
            dim = features[0].shape[1] if projection is None else projection.shape[1]
            norm = fit_normaliser(features, shared=normaliser_groups(settings, dim), projection=projection)
        expected = features[0].shape[1] if norm.projection is None else norm.projection.shape[0]
        if expected != features[0].shape[1]:
            raise InputDataError(f"the {arm} normaliser takes {expected} channels, the features have {features[0].shape[1]}")
        out[arm] = PreprocessedArm(arm=arm, sequences=[norm.apply(f) for f in features],
                                   streams=streams, normaliser=norm, dropped=dropped.get(arm, []))
    return out
