"""The PR2 in Rerun: its URDF through Rerun's own importer, its joints posed from RobotState.

The model is the prepared URDF SAPIEN and pinocchio load (:func:`robot.model.prepared_urdf_path`),
logged once, statically, with ``log_file_from_path``: Rerun's URDF importer puts the meshes
under ``/pr2`` (the robot's name), each link's geometry in the named transform frame of the
link, and the joints' origins on ``/tf_static``. The joints are posed by logging, on
:data:`JOINT_TRANSFORMS`, the transform of every joint that moved
(``rerun.urdf.UrdfJoint.compute_transform``: parent and child link frames set), which
overrides the static origin of that child link (Rerun >= 0.28: named frames, not entity paths).

Frames: everything on the bus is in the torso frame (``torso_lift_link``), drawn under the
entity ``world`` (implicit frame ``tf#/world``). The robot is hung below it by one more
transform, ``tf#/world`` -> ``base_footprint`` (the URDF's root), the inverse of the base's
chain up to the torso at the current torso height; the URDF's ``torso_lift_link`` frame
then coincides with ``world``.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import rerun as rr
from rerun.urdf import UrdfJoint, UrdfTree
from scipy.spatial.transform import Rotation

from robot.model import TORSO_LINK, prepared_urdf_path
from robot.transforms import invert_transform, matrix_to_xyz_quat
from schemas import messages as m

#: root of the robot's geometry (the importer's default: the robot's name)
ROBOT_ENTITY = "pr2"
#: entity the joint transforms (and the torso -> base link) are logged on
JOINT_TRANSFORMS = f"{ROBOT_ENTITY}/joint_transforms"
#: the torso frame every pose of the bus is expressed in, as a Rerun frame
WORLD_FRAME = "tf#/world"
#: a joint is re-logged when it moved by more than this (rad, or m for the torso)
JOINT_TOLERANCE = 1e-4


def joint_matrix(joint: UrdfJoint, value: float) -> np.ndarray:
    """(4, 4) parent_link_from_child_link of ``joint`` at ``value`` (rad or m), as the URDF says."""
    origin = np.eye(4)
    origin[:3, :3] = Rotation.from_euler("xyz", joint.origin_rpy).as_matrix()
    origin[:3, 3] = joint.origin_xyz
    motion = np.eye(4)
    axis = np.asarray(joint.axis, dtype=float)
    if joint.joint_type == "prismatic":
        motion[:3, 3] = axis * value
    elif joint.joint_type in ("revolute", "continuous"):
        motion[:3, :3] = Rotation.from_rotvec(axis / np.linalg.norm(axis) * value).as_matrix()
    return origin @ motion


class RobotModel:
    """The PR2's URDF for drawing: which joints move, and how the base hangs off the torso frame."""

    def __init__(self, urdf_path: Path | None = None) -> None:
        self.urdf_path = Path(urdf_path) if urdf_path is not None else prepared_urdf_path()
        self.tree = UrdfTree.from_file_path(self.urdf_path)
        self.root_link = self.tree.root_link().name
        self.joints: dict[str, UrdfJoint] = {j.name: j for j in self.tree.joints()}
        by_child = {j.child_link: j for j in self.joints.values()}
        chain: list[UrdfJoint] = []
        link = TORSO_LINK
        while link != self.root_link:
            joint = by_child[link]
            chain.append(joint)
            link = joint.parent_link
        #: joints from the root link up to the torso link, root first
        self.base_chain: tuple[UrdfJoint, ...] = tuple(reversed(chain))

    def link_names(self) -> list[str]:
        return [self.root_link] + [j.child_link for j in self.joints.values()]

    def torso_from_root(self, positions: dict[str, float]) -> np.ndarray:
        """(4, 4) torso_lift_link_from_base_footprint at the given joint positions."""
        root_from_torso = np.eye(4)
        for joint in self.base_chain:
            root_from_torso = root_from_torso @ joint_matrix(joint, positions.get(joint.name, 0.0))
        return invert_transform(root_from_torso)


class RobotPoser:
    """Turns robot states into the transforms that pose the model (only joints that moved)."""

    def __init__(self, model: RobotModel, tolerance: float = JOINT_TOLERANCE) -> None:
        self.model = model
        self.tolerance = tolerance
        self._logged: dict[str, float] = {}
        self._base_logged: float | None = None

    def transforms(self, state: m.RobotState) -> Iterator[rr.Transform3D]:
        positions = dict(zip(state.joint_names, state.joint_positions_rad, strict=False))
        base_key = sum(positions.get(j.name, 0.0) for j in self.model.base_chain if j.joint_type != "fixed")
        if self._base_logged is None or abs(base_key - self._base_logged) > self.tolerance:
            self._base_logged = base_key
            pose = matrix_to_xyz_quat(self.model.torso_from_root(positions))
            yield rr.Transform3D(
                translation=pose[:3], quaternion=pose[3:], parent_frame=WORLD_FRAME, child_frame=self.model.root_link
            )
        for name, value in positions.items():
            joint = self.model.joints.get(name)
            if joint is None or joint.joint_type == "fixed":
                continue
            last = self._logged.get(name)
            if last is not None and abs(value - last) <= self.tolerance:
                continue
            self._logged[name] = value
            yield joint.compute_transform(float(value), clamp=False)
