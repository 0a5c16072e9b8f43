"""Name-based map between SAPIEN's active joints and pinocchio's q/v layout (a test helper:
the simulator and the executor map joints by name through ``robot.model`` instead)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot.errors import RobotModelError


@dataclass(frozen=True)
class JointMap:
    """Name-based map between SAPIEN's active-joint order and pinocchio's q/v layout.

    ``sapien_names``: (30,) the active joints in SAPIEN order. ``pin_q_index[i]`` is the first
    index of SAPIEN joint i in pinocchio's q (34,), ``pin_v_index[i]`` its index in v (30,);
    ``pin_is_continuous[i]`` is True when pinocchio stores it as a (cos, sin) pair.
    """

    sapien_names: tuple[str, ...]
    pin_q_index: np.ndarray
    pin_v_index: np.ndarray
    pin_is_continuous: np.ndarray
    pin_nq: int
    pin_nv: int

    def sapien_index(self, name: str) -> int:
        try:
            return self.sapien_names.index(name)
        except ValueError:
            raise RobotModelError(f"unknown joint '{name}'") from None

    def pin_q_from_sapien(self, qpos: np.ndarray) -> np.ndarray:
        """(30,) SAPIEN joint positions -> (34,) pinocchio configuration."""
        qpos = np.asarray(qpos, dtype=float)
        if qpos.shape != (len(self.sapien_names),):
            raise RobotModelError(f"expected ({len(self.sapien_names)},) joint positions, got {qpos.shape}")
        q = np.zeros(self.pin_nq)
        cont = self.pin_is_continuous
        q[self.pin_q_index[~cont]] = qpos[~cont]
        q[self.pin_q_index[cont]] = np.cos(qpos[cont])
        q[self.pin_q_index[cont] + 1] = np.sin(qpos[cont])
        return q

    def sapien_from_pin_q(self, q: np.ndarray) -> np.ndarray:
        """(34,) pinocchio configuration -> (30,) SAPIEN joint positions (rolls in (-pi, pi])."""
        q = np.asarray(q, dtype=float)
        if q.shape != (self.pin_nq,):
            raise RobotModelError(f"expected ({self.pin_nq},) pinocchio configuration, got {q.shape}")
        out = q[self.pin_q_index].copy()
        cont = self.pin_is_continuous
        out[cont] = np.arctan2(q[self.pin_q_index[cont] + 1], q[self.pin_q_index[cont]])
        return out

    def pin_v_from_sapien(self, qvel: np.ndarray) -> np.ndarray:
        """(30,) SAPIEN joint velocities -> (30,) pinocchio velocity vector."""
        qvel = np.asarray(qvel, dtype=float)
        v = np.zeros(self.pin_nv)
        v[self.pin_v_index] = qvel
        return v


def build_joint_map(sapien_names: list[str] | tuple[str, ...], pin_model: object) -> JointMap:
    """Map SAPIEN active joints onto a pinocchio model's joints by name."""
    q_index, v_index, continuous = [], [], []
    for name in sapien_names:
        if not pin_model.existJointName(name):  # type: ignore[attr-defined]
            raise RobotModelError(f"joint '{name}' is in SAPIEN but not in pinocchio")
        jid = pin_model.getJointId(name)  # type: ignore[attr-defined]
        joint = pin_model.joints[jid]  # type: ignore[attr-defined]
        if joint.nv != 1:
            raise RobotModelError(f"joint '{name}' has {joint.nv} dofs; expected 1")
        q_index.append(joint.idx_q)
        v_index.append(joint.idx_v)
        continuous.append(joint.nq == 2)
    return JointMap(
        sapien_names=tuple(sapien_names),
        pin_q_index=np.asarray(q_index, dtype=int),
        pin_v_index=np.asarray(v_index, dtype=int),
        pin_is_continuous=np.asarray(continuous, dtype=bool),
        pin_nq=int(pin_model.nq),  # type: ignore[attr-defined]
        pin_nv=int(pin_model.nv),  # type: ignore[attr-defined]
    )
