"""Observations in one normalised feature space (paper 4.2.2, docs/algorithms.md section 8.3).

Pure logic, no I/O. An observation is the paper's ``y in SE(3)^(n+2) x R^2``: both tool
poses, both gripper openings and the pose of every task object, all in the torso frame. Its
feature vector (D,), ``D = 2 * 13 + 12 * n``, is, for the left arm then the right arm:
the tool position / ``position_scale_m`` (3), its rotation matrix flattened row-major /
(sqrt 2 * ``rotation_scale_rad``) (9), the gripper opening / ``gripper_scale_m`` (1); then
for each object in name order: its position / ``position_scale_m`` (3) and rotation matrix
/ (sqrt 2 * ``rotation_scale_rad``) (9).

So a Euclidean distance of 1 is ``position_scale_m`` of any position, ``rotation_scale_rad``
of any rotation (the chordal distance ``||R1 - R2||_F = 2 sqrt 2 sin(theta / 2)``, about
``sqrt 2 theta`` for small angles; rotation matrices have no quaternion sign ambiguity) or
``gripper_scale_m`` of a gripper. The scales are fixed physical units, not fitted to the
data: distances between two observations do not change when a demonstration (or a
correction) is added, and a channel that barely varies in the demonstrations (an idle arm,
a block that never moves) is not blown up into noise as per-channel standardisation would.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from robot.errors import TransformError
from robot.transforms import quaternions_to_matrices
from schemas import messages as m
from services.planner.errors import FsaError

#: per-arm width of the feature vector: position 3, rotation 9, gripper 1
ARM_FEATURES = 13
#: per-object width: position 3, rotation 9
OBJECT_FEATURES = 12


#: the frame the transition classifiers see the observation in (:attr:`FeatureConfig.classifier_frame`)
ClassifierFrame = Literal["torso", "node"]


class FeatureConfig(BaseModel):
    """Scales of the observation feature space (one unit of distance each)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    position_scale_m: float = Field(default=0.05, gt=0, description="tool or object displacement worth one unit of distance")
    rotation_scale_rad: float = Field(default=0.5, gt=0, description="tool or object rotation worth one unit of distance")
    gripper_scale_m: float = Field(default=0.01, gt=0, description="gripper opening change worth one unit of distance")
    classifier_frame: ClassifierFrame = Field(
        default="torso",
        description=(
            "the frame the transition classifiers see the observation in: 'torso' (the paper's), or 'node': a node's classifier "
            "sees its arm's tool and every object relative to the object its exemplars' segments are framed in "
            "(docs/algorithms.md section 8.4)"
        ),
    )


@dataclass(frozen=True)
class Observation:
    """What the robot observes at one instant: both arms' 8-D samples ``[x, y, z, qx, qy, qz, qw,
    gripper_opening_m]`` (tool in the torso frame) and object name -> (7,) ``torso_from_object``."""

    left: np.ndarray
    right: np.ndarray
    objects: Mapping[str, np.ndarray]


def demo_observation(demo: m.Demonstration, t: int) -> Observation:
    """The observation at sample ``t`` of ``demo``: each object's pose then, or its first-seen pose
    if it had not been seen yet (objects never seen in the demonstration are absent)."""
    objects: dict[str, np.ndarray] = {}
    for name, series in demo.object_poses.items():
        pose = series[t] if t < len(series) else None
        if pose is None:
            pose = next((p for p in series if p is not None), None)
        if pose is not None:
            objects[name] = np.asarray(pose, dtype=float)
    return Observation(left=np.asarray(demo.left[t], dtype=float), right=np.asarray(demo.right[t], dtype=float), objects=objects)


def live_observation(state: m.RobotState, objects: m.ObjectPoses | None) -> Observation:
    """The observation now: the measured tool poses and grippers, perception's latest object poses."""
    arms = {a: getattr(state, a) for a in m.ARMS}
    samples = {a: np.array([*s.torso_from_tool.as_list(), s.gripper_opening_m], dtype=float) for a, s in arms.items()}
    seen = {} if objects is None else {
        o.name: np.asarray(o.torso_from_object.as_list(), dtype=float) for o in objects.objects if o.torso_from_object is not None
    }
    return Observation(left=samples["left"], right=samples["right"], objects=seen)


def rotation_matrices(quat_xyzw: np.ndarray) -> np.ndarray:
    """(..., 3, 3) the rotations of quaternions (..., 4) ``[x, y, z, w]`` (any norm, either sign);
    :class:`FsaError` for a zero or non-finite one (:func:`robot.transforms.quaternions_to_matrices`)."""
    try:
        return quaternions_to_matrices(quat_xyzw)
    except TransformError as exc:
        raise FsaError(f"an observed orientation is {exc}") from None


@dataclass(frozen=True)
class FeatureSpace:
    """The feature layout (which objects, in name order) and its scales."""

    object_names: tuple[str, ...]
    config: FeatureConfig = FeatureConfig()

    @property
    def dim(self) -> int:
        return 2 * ARM_FEATURES + OBJECT_FEATURES * len(self.object_names)

    def features(self, obs: Observation, *, frame: str | None = None, arm: str = "left") -> np.ndarray:
        """(D,) the observation's feature vector (see the module docstring); :class:`FsaError`
        when an object of the layout is not in the observation. With ``frame`` (an object of the
        layout) the poses of ``arm``'s tool and of every object are taken relative to that
        object's (``frame_from_tool``, ``frame_from_object``) instead of the torso: the frame
        object's own entry is then the identity, and the distances measure where the arm and the
        objects are relative to it. The other arm keeps the torso frame: an arm at rest stays
        put in the torso, not relative to an object it does not work on."""
        return self.features_of([obs], frame=frame, arm=arm)[0]

    def features_of(self, observations: Sequence[Observation], *, frame: str | None = None, arm: str = "left") -> np.ndarray:
        """(N, D) feature vectors of ``observations`` (see :meth:`features`)."""
        if frame is not None and frame not in self.object_names:
            raise FsaError(f"the feature frame {frame!r} is not an object of the layout {list(self.object_names)}")
        if arm not in m.ARMS:
            raise FsaError(f"arm must be one of {m.ARMS}, not {arm!r}")
        if not observations:
            return np.zeros((0, self.dim))
        cfg = self.config
        poses = []  # per observation: left 7, right 7, then each object's 7: (N, 2 + n, 7)
        grippers = np.array([[o.left[7], o.right[7]] for o in observations], dtype=float)
        for o in observations:
            row = [np.asarray(o.left, dtype=float)[:7], np.asarray(o.right, dtype=float)[:7]]
            for name in self.object_names:
                pose = o.objects.get(name)
                if pose is None:
                    raise FsaError(f"object {name!r} is not observed: it is part of every demonstration's observations")
                row.append(np.asarray(pose, dtype=float)[:7])
            poses.append(row)
        p = np.asarray(poses, dtype=float)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(grippers))):
            raise FsaError("an observation has non-finite values")
        positions_m, matrices = p[..., :3], rotation_matrices(p[..., 3:7])  # (N, 2 + n, 3), (N, 2 + n, 3, 3)
        if frame is not None:  # frame_from_x = inv(torso_from_frame) @ torso_from_x, for the arm's tool and the objects
            j = 2 + self.object_names.index(frame)
            moved = [m.ARMS.index(arm), *range(2, p.shape[1])]
            to_frame = np.swapaxes(matrices[:, j], -1, -2)[:, None]  # (N, 1, 3, 3): frame_from_torso's rotation
            positions_m, matrices = positions_m.copy(), matrices.copy()
            positions_m[:, moved] = (to_frame @ (positions_m[:, moved] - positions_m[:, j : j + 1])[..., None])[..., 0]
            matrices[:, moved] = to_frame @ matrices[:, moved]
        positions = positions_m / cfg.position_scale_m
        rotations = matrices.reshape(*p.shape[:2], 9) / (math.sqrt(2.0) * cfg.rotation_scale_rad)
        arms = [np.concatenate([positions[:, a], rotations[:, a], grippers[:, a : a + 1] / cfg.gripper_scale_m], axis=1) for a in (0, 1)]
        objects = [np.concatenate([positions[:, 2 + j], rotations[:, 2 + j]], axis=1) for j in range(len(self.object_names))]
        return np.concatenate([*arms, *objects], axis=1)


def common_objects(demos: Sequence[m.Demonstration]) -> tuple[str, ...]:
    """Objects seen in every one of ``demos``, in name order: the feature layout's objects."""
    names: set[str] | None = None
    for demo in demos:
        seen = {n for n, series in demo.object_poses.items() if any(p is not None for p in series)}
        names = seen if names is None else names & seen
    return tuple(sorted(names or ()))
