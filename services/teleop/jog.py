"""Pure jog arithmetic: a small motion of a tool pose, in the torso frame."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from schemas.geometry import Pose

#: Largest jog a single command may ask for; bigger ones are refused (a typo, not a motion).
MAX_STEP_M = 0.10
MAX_STEP_RAD = 0.5


class JogError(ValueError):
    pass


def jog_pose(torso_from_tool: Pose, *, dxyz_m: tuple[float, float, float] = (0.0, 0.0, 0.0), drpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Pose:
    """Translate by ``dxyz_m`` (torso axes) and rotate by roll/pitch/yaw ``drpy_rad`` about
    the tool's own axes. Refuses steps above :data:`MAX_STEP_M` / :data:`MAX_STEP_RAD`."""
    d = np.asarray(dxyz_m, dtype=float)
    r = np.asarray(drpy_rad, dtype=float)
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(r))):
        raise JogError("jog steps must be finite numbers")
    if np.linalg.norm(d) > MAX_STEP_M or np.linalg.norm(r) > MAX_STEP_RAD:
        raise JogError(f"a jog step is at most {MAX_STEP_M} m and {MAX_STEP_RAD} rad")
    p = np.array(torso_from_tool.position.as_list()) + d
    q = Rotation.from_quat(torso_from_tool.orientation.as_list()) * Rotation.from_euler("xyz", r)
    return Pose.from_list([*p, *q.as_quat()])


#: key -> (dxyz unit, drpy unit, gripper delta sign); scaled by the step sizes.
KEYMAP: dict[str, tuple[tuple[int, int, int], tuple[int, int, int], int]] = {
    "w": ((1, 0, 0), (0, 0, 0), 0),
    "s": ((-1, 0, 0), (0, 0, 0), 0),
    "a": ((0, 1, 0), (0, 0, 0), 0),
    "d": ((0, -1, 0), (0, 0, 0), 0),
    "r": ((0, 0, 1), (0, 0, 0), 0),
    "f": ((0, 0, -1), (0, 0, 0), 0),
    "u": ((0, 0, 0), (1, 0, 0), 0),
    "j": ((0, 0, 0), (-1, 0, 0), 0),
    "i": ((0, 0, 0), (0, 1, 0), 0),
    "k": ((0, 0, 0), (0, -1, 0), 0),
    "y": ((0, 0, 0), (0, 0, 1), 0),
    "h": ((0, 0, 0), (0, 0, -1), 0),
    "o": ((0, 0, 0), (0, 0, 0), 1),
    "c": ((0, 0, 0), (0, 0, 0), -1),
}

#: key -> teleop event kind (with the keyboard's arm); see tools/teleop_cmd.py.
EVENT_KEYS: dict[str, str] = {
    " ": "stop",
    "b": "demo_start",
    "e": "demo_end",
    "t": "arm_switch",
    "g": "resume",
    "p": "replay_task",
    "x": "stop+correction",
}

KEY_HELP = """keys: w/s a/d r/f move x/y/z   u/j i/k y/h roll/pitch/yaw   o/c open/close gripper
      b begin demo   e end demo   t switch arm   space STOP   x stop and start a correction
      g resume   p replay the learned task   q quit"""
