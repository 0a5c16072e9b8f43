"""The PR2 description: where it comes from, how it is prepared, and how joints are named.

The URDF and meshes come from the ``example-robot-data`` wheel (found through the installed
distribution's file list, never a hard-coded path). :func:`prepared_urdf_path` writes, once
per source version, a copy that both SAPIEN and pinocchio load:

- ``<transmission>`` and ``<gazebo>`` blocks removed (SAPIEN's parser rejects or ignores them);
- ``<mimic>`` tags removed: SAPIEN turns them into soft tendons that lock the PR2 gripper, so
  the gripper is coupled in software instead (the simulator does it every step); pinocchio then has
  the same 30 independent joints (nq 34, nv 30: the continuous forearm and wrist rolls are
  cos/sin pairs in pinocchio);
- ``package://`` mesh paths resolved to absolute paths inside the wheel.

The copy goes into a cache directory (``$LFD_SIM_CACHE`` or the system temp dir), named by a
hash of its content, written atomically so concurrent processes never see a partial file.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import logging
import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np

from robot.errors import RobotModelError

logger = logging.getLogger(__name__)

Arm = Literal["left", "right"]
ARMS: tuple[Arm, Arm] = ("left", "right")

#: Frame every pose of the project is expressed in.
TORSO_LINK = "torso_lift_link"
#: Tool frame per arm (between the fingertips, about 1.5 cm beyond the pad centres).
TOOL_FRAMES: dict[Arm, str] = {"left": "l_gripper_tool_frame", "right": "r_gripper_tool_frame"}
#: Head camera optical frame (z forward, x right, y down), on the sensor mount of the head.
HEAD_CAMERA_LINK = "wide_stereo_optical_frame"

_ARM_JOINT_SUFFIXES = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upper_arm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
_PREFIX: dict[Arm, str] = {"left": "l", "right": "r"}

#: The 7 arm joints of each arm, in kinematic order (shoulder to wrist).
ARM_JOINTS: dict[Arm, tuple[str, ...]] = {
    arm: tuple(f"{_PREFIX[arm]}_{s}" for s in _ARM_JOINT_SUFFIXES) for arm in ARMS
}
#: Continuous (unlimited) joints of each arm.
CONTINUOUS_ARM_JOINTS: dict[Arm, tuple[str, ...]] = {
    arm: (f"{_PREFIX[arm]}_forearm_roll_joint", f"{_PREFIX[arm]}_wrist_roll_joint") for arm in ARMS
}


@dataclass(frozen=True)
class GripperJoints:
    """The six joints of one PR2 gripper (mimic coupling removed; coupled in software)."""

    l_finger: str
    r_finger: str
    l_finger_tip: str
    r_finger_tip: str
    l_parallel_root: str
    r_parallel_root: str

    @classmethod
    def of(cls, arm: Arm) -> "GripperJoints":
        p = f"{_PREFIX[arm]}_gripper"
        return cls(
            l_finger=f"{p}_l_finger_joint",
            r_finger=f"{p}_r_finger_joint",
            l_finger_tip=f"{p}_l_finger_tip_joint",
            r_finger_tip=f"{p}_r_finger_tip_joint",
            l_parallel_root=f"{p}_l_parallel_root_joint",
            r_parallel_root=f"{p}_r_parallel_root_joint",
        )

    def names(self) -> tuple[str, ...]:
        return (
            self.l_finger,
            self.r_finger,
            self.l_finger_tip,
            self.r_finger_tip,
            self.l_parallel_root,
            self.r_parallel_root,
        )


GRIPPER_JOINTS: dict[Arm, GripperJoints] = {arm: GripperJoints.of(arm) for arm in ARMS}

#: Pad gap (m) as an affine function of the finger angle q (rad), measured in SAPIEN:
#: gap = PAD_GAP_SLOPE_M_PER_RAD * q + PAD_GAP_OFFSET_M.
PAD_GAP_SLOPE_M_PER_RAD = 0.176
PAD_GAP_OFFSET_M = -0.0017
#: Finger angle limits from the URDF (rad).
FINGER_ANGLE_MAX_RAD = 0.548


def finger_angle_from_opening(opening_m: float) -> float:
    """Finger angle (rad) that gives a pad gap of ``opening_m`` metres, clipped to the limits."""
    q = (float(opening_m) - PAD_GAP_OFFSET_M) / PAD_GAP_SLOPE_M_PER_RAD
    return float(np.clip(q, 0.0, FINGER_ANGLE_MAX_RAD))


def opening_from_finger_angle(angle_rad: float) -> float:
    """Pad gap (m, >= 0) at finger angle ``angle_rad``."""
    return max(0.0, PAD_GAP_SLOPE_M_PER_RAD * float(angle_rad) + PAD_GAP_OFFSET_M)


#: Largest commandable gripper opening (m).
GRIPPER_OPENING_MAX_M = opening_from_finger_angle(FINGER_ANGLE_MAX_RAD)

_DIST = "example-robot-data"
_URDF_SUFFIX = "robots/pr2_description/urdf/pr2.urdf"
#: Bump when the preparation below changes, so cached copies are regenerated.
_PREPARATION_VERSION = "1"


@lru_cache(maxsize=1)
def source_urdf_path() -> Path:
    """The PR2 URDF inside the installed ``example-robot-data`` distribution."""
    try:
        dist = importlib.metadata.distribution(_DIST)
    except importlib.metadata.PackageNotFoundError as exc:
        raise RobotModelError(
            f"the '{_DIST}' package is not installed; `pip install {_DIST}==6.0.0`"
        ) from exc
    for entry in dist.files or ():
        if str(entry).replace("\\", "/").endswith(_URDF_SUFFIX):
            path = Path(dist.locate_file(entry)).resolve()
            if path.is_file():
                return path
    raise RobotModelError(f"no {_URDF_SUFFIX} in the installed '{_DIST}' distribution")


def _share_dir(urdf: Path) -> Path:
    """The ``share`` directory holding ``example-robot-data/robots/pr2_description``."""
    # .../share/example-robot-data/robots/pr2_description/urdf/pr2.urdf
    return urdf.parents[4]


def _resolve_package_uri(uri: str, share_dir: Path) -> str:
    rest = uri[len("package://") :]
    for root in (share_dir, share_dir / "example-robot-data" / "robots"):
        candidate = root / rest
        if candidate.is_file():
            return str(candidate)
    raise RobotModelError(f"cannot resolve mesh '{uri}' under {share_dir}")


def prepare_urdf_text(urdf_text: str, *, share_dir: Path) -> str:
    """Return the SAPIEN/pinocchio-ready URDF for ``urdf_text`` (see the module docstring)."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as exc:
        raise RobotModelError(f"the PR2 URDF does not parse: {exc}") from exc
    for tag in ("transmission", "gazebo"):
        for element in root.findall(tag):
            root.remove(element)
    for joint in root.iter("joint"):
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
    for mesh in root.iter("mesh"):
        filename = mesh.get("filename", "")
        if filename.startswith("package://"):
            mesh.set("filename", _resolve_package_uri(filename, share_dir))
    return ET.tostring(root, encoding="unicode")


def cache_dir() -> Path:
    """Directory for generated files: ``$LFD_SIM_CACHE`` or ``<tmp>/lfd-sim-cache``."""
    path = Path(os.environ.get("LFD_SIM_CACHE") or Path(tempfile.gettempdir()) / "lfd-sim-cache")
    path.mkdir(parents=True, exist_ok=True)
    return path


@lru_cache(maxsize=4)
def prepared_urdf_path(directory: Path | None = None) -> Path:
    """Write (if needed) and return the prepared PR2 URDF. Idempotent and process-safe."""
    source = source_urdf_path()
    text = prepare_urdf_text(source.read_text(), share_dir=_share_dir(source))
    digest = hashlib.sha256((_PREPARATION_VERSION + text).encode()).hexdigest()[:16]
    out_dir = Path(directory) if directory is not None else cache_dir()
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"pr2_sim_{digest}.urdf"
    if not target.is_file():
        fd, tmp = tempfile.mkstemp(dir=out_dir, suffix=".urdf.part")
        with os.fdopen(fd, "w") as handle:
            handle.write(text)
        os.replace(tmp, target)
        logger.info("prepared PR2 URDF at %s", target)
    return target


def load_pinocchio_model() -> object:
    """The pinocchio ``Model`` of the prepared URDF (fixed base at the origin)."""
    import pinocchio as pin

    try:
        return pin.buildModelFromUrdf(str(prepared_urdf_path()))
    except Exception as exc:  # pinocchio raises plain ValueError/RuntimeError
        raise RobotModelError(f"pinocchio cannot load the PR2 URDF: {exc}") from exc
