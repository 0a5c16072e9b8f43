"""``assembly``: screw a table leg into a table top (the paper's section 4.3.1, an IKEA LACK).

Objects (torso frame, z up):

- ``top``: the table top, a 26 x 26 x 2.5 cm plate (1.2 kg) lying on the table, with a
  square 2 x 2 cm through hole at ``HOLE_IN_TOP_M`` (the table below closes it), its rim
  chamfered 2 mm at 45 degrees (``HOLE_CHAMFER_M``, a lead-in). ArUco markers 40 and 41 on
  its upper face.
- ``leg``: a 5 x 5 x 24 cm leg (0.15 kg) lying on the table, with a round screw (a bolt,
  12 mm across, 1.8 cm long) protruding from one end. Leg frame: origin at the leg body's centre, z along the leg from
  the screw end to the free end, x the face that is up while it lies (markers 43 and 42,
  in that order from the free end: the order both decode in at the far family's grazing
  view). Its configuration yaw is the direction its free end points.

Thread model (a helical joint realised with PhysX): the screw is a real collision box and
the hole real walls, so the screw only goes in where the hole is. Once the screw tip is
``ENGAGE_DEPTH_M`` below the top's surface, within ``ENGAGE_RADIUS_M`` of the hole axis and
the leg within ``ENGAGE_TILT_RAD`` of the axis, :meth:`AssemblyTask.on_tick` engages the
thread: a D6 joint from the hole (anchor: hole centre on the surface, x along the hole axis)
to the screw tip (x along the leg) with

- both lateral axes locked (the thread centres the screw);
- a stiff swing drive (``THREAD_SWING_STIFFNESS``) holding the leg along the axis (its
  target is untwisted: a twisted target made the swing drive unstable);
- twist free, with viscous thread friction ``THREAD_FRICTION_NMS`` (the reaction acts on the
  top, which the other arm holds steady);
- the axial position driven (stiffness ``THREAD_AXIAL_STIFFNESS`` N/m, force limit
  ``THREAD_AXIAL_FORCE_LIMIT_N``: beyond it the thread strips) to
  ``x_engage + THREAD_LEAD_M / (2 pi) * (twist - twist_engage)``, updated every control tick
  from the measured twist (right-hand thread: clockwise seen from above drives it in),
  clamped to the seat by a hard limit.

The joint is made and removed through :meth:`sim.world.World.attach_joint` /
:meth:`~sim.world.World.detach_joint`; ``state["joint"]`` holds it while engaged and
``state["twist_rad"]`` the leg's turning since engagement (clockwise negative).

So pushing moves the leg by force / stiffness only (a 100 N push: 0.5 mm), and only turning
it by wrist rotation screws it down: ``SCREW_LENGTH_M - ENGAGE_DEPTH_M`` of travel needs two
turns. Backing it out above the engagement depth disengages the thread. Joined bodies do not
collide in PhysX; the hard axial limit stands in for the leg's shoulder on the top.

Success (from the physics state): the top lies flat on the table; the leg is seated (screw
tip within ``SEAT_TOLERANCE_M`` of full depth, on the hole axis), upright within
``MAX_TILT_RAD``, touched by neither gripper, and still (speed and spin from its pose change
over the last tick: PhysX under-reports a jointed body's angular velocity).

Configuration families (``params["family"]``):

- ``straight``: the leg lies near the robot, its screw end towards it; the standard grasp
  at its middle works.
- ``far``: the leg's middle is beyond the arm's reach (the standard reach stops short); it
  must be grasped near its screw end, pulled closer and re-grasped.
- ``difficult-angle``: the leg lies across the standard grasp's fingers (yaw 75 to 100
  degrees either way), so the standard grasp's fingers come down on the leg and close over
  it: a miss; a grasp with the wrist turned to the leg works.

Named configurations: ``demo-1`` .. ``demo-8`` (straight-ish layouts for teaching, the
paper's eight demonstrations), ``straight-1`` .. ``straight-4``, ``far-1`` .. ``far-3``,
``difficult-angle-1`` .. ``difficult-angle-3`` (the paper's ten trials); ``seed-<n>`` draws
family ``FAMILIES[n % 3]`` and its layout from the seeded sampler.
"""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np
from scipy.spatial.transform import Rotation

from robot.transforms import rot_z, wrap_near
from sim.errors import TaskError
from sim.fiducials import face_marker
from sim.objects import BoxPart, ObjectSpec
from sim.tasks.base import (
    TABLE_TOP_Z_TORSO_M,
    Task,
    TaskConfig,
    WorldView,
    pose_xyz_yaw,
    register_task,
    table_spec,
)

logger = logging.getLogger(__name__)

# ------------------------------------------------------------------ geometry (m, kg)

#: Leg body half extents, leg frame (z along the leg).
LEG_HALF_M = (0.025, 0.025, 0.12)
LEG_MASS_KG = 0.15
#: The screw's bounding box (half extents); it protrudes from the leg's -z end, a cylinder of
#: radius SCREW_RADIUS_M. A round screw enters the square hole off its axis by up to
#: HOLE_HALF_M - SCREW_RADIUS_M whatever its turn; the chamfer leads in 2 mm more (a square
#: screw turned 33 degrees, as the teacher carries it, had 1.7 mm of room: replays with the leg
#: tilted 1-1.5 degrees in the fingers came to rest on the rim).
SCREW_HALF_M = (0.006, 0.006, 0.009)
SCREW_RADIUS_M = SCREW_HALF_M[0]
SCREW_LENGTH_M = 2.0 * SCREW_HALF_M[2]
#: Table top plate half extents and mass.
TOP_HALF_M = (0.13, 0.13, 0.0125)
TOP_MASS_KG = 1.2
#: Hole centre in the top's frame (x, y) and the hole's half side (square, through).
HOLE_IN_TOP_M = (-0.05, 0.02)
HOLE_HALF_M = 0.010
#: The hole's rim is chamfered at 45 degrees this deep (m): a lead-in, as a drilled hole has.
HOLE_CHAMFER_M = 0.002
#: Where the holding arm presses on the top, in the top's frame (x, y).
HOLD_POINT_IN_TOP_M = (-0.07, 0.11)
LEG_COLOR = (0.92, 0.90, 0.85, 1.0)
TOP_COLOR = (0.95, 0.95, 0.93, 1.0)
SCREW_COLOR = (0.55, 0.55, 0.58, 1.0)
TOP_MARKER_IDS = (40, 41)
LEG_MARKER_IDS = (43, 42)
TOP_MARKER_SIZE_M = 0.04
LEG_MARKER_SIZE_M = 0.0375
#: Marker placement: on the top's upper face (x, y), on the leg's +x face along its length.
TOP_MARKER_OFFSETS_M = ((0.07, -0.08), (-0.06, -0.08))
LEG_MARKER_OFFSETS_M = (0.07, -0.05)
#: The table extends further than the other tasks' so a far leg still lies on it.
TABLE_X_M = (0.40, 1.10)

# ------------------------------------------------------------------ thread model

THREAD_LEAD_M = 0.0075
ENGAGE_DEPTH_M = 0.003
ENGAGE_RADIUS_M = 0.005
ENGAGE_TILT_RAD = np.radians(8.0)
THREAD_AXIAL_STIFFNESS = 2.0e5
THREAD_AXIAL_DAMPING = 500.0
THREAD_AXIAL_FORCE_LIMIT_N = 500.0
THREAD_SWING_STIFFNESS = 40.0
THREAD_SWING_DAMPING = 0.5
THREAD_FRICTION_NMS = 0.05
#: The thread lets go when the tip rises above this depth (m below the surface).
DISENGAGE_DEPTH_M = 0.001

# ------------------------------------------------------------------ predicate

SEAT_TOLERANCE_M = 0.002
MAX_AXIS_OFFSET_M = 0.003
MAX_TILT_RAD = np.radians(5.0)
#: The top must still lie flat on the table (its centre's height within this, m).
TOP_ON_TABLE_TOLERANCE_M = 0.005
MAX_RESTING_SPEED_M_S = 0.02
MAX_RESTING_SPIN_RAD_S = 0.3

# ------------------------------------------------------------------ configurations

FAMILIES = ("straight", "far", "difficult-angle")
#: Sampler ranges per family: leg centre x, y and yaw (rad, direction of the free end).
_LEG_RANGES: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "straight": ((0.53, 0.58), (0.23, 0.29), (-0.2, 0.2)),
    "far": ((0.88, 0.91), (0.21, 0.27), (-0.12, 0.12)),
    "difficult-angle": ((0.54, 0.58), (0.28, 0.32), (np.radians(75.0), np.radians(100.0))),
}
TOP_X_M = (0.60, 0.64)
TOP_Y_M = (-0.06, -0.02)
TOP_YAW_RAD = (-0.1, 0.1)

#: Leg lying with yaw 0: leg x up, leg z along torso x (free end away from the robot).
_LYING_ROTATION = np.column_stack([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])

#: (leg x, y, yaw), (top x, y, yaw), family, teacher speed.
_Layout = tuple[tuple[float, float, float], tuple[float, float, float], str, float]
_NAMED: dict[str, _Layout] = {
    "demo-1": ((0.55, 0.26, 0.0), (0.62, -0.04, 0.0), "straight", 1.0),
    "demo-2": ((0.57, 0.24, 0.12), (0.61, -0.05, 0.05), "straight", 1.0),
    "demo-3": ((0.54, 0.28, -0.15), (0.63, -0.03, -0.06), "straight", 1.0),
    "demo-4": ((0.56, 0.25, 0.08), (0.60, -0.02, 0.08), "straight", 1.0),
    "demo-5": ((0.58, 0.27, -0.05), (0.64, -0.06, -0.02), "straight", 1.0),
    "demo-6": ((0.53, 0.23, 0.18), (0.62, -0.05, 0.0), "straight", 1.0),
    "demo-7": ((0.55, 0.29, -0.1), (0.61, -0.03, 0.1), "straight", 1.0),
    "demo-8": ((0.55, 0.26, 0.0), (0.62, -0.04, 0.0), "straight", 1.4),
    "straight-1": ((0.56, 0.25, 0.05), (0.62, -0.04, 0.03), "straight", 1.0),
    "straight-2": ((0.54, 0.27, -0.12), (0.60, -0.05, -0.05), "straight", 1.0),
    "straight-3": ((0.58, 0.24, 0.15), (0.63, -0.03, 0.06), "straight", 1.0),
    "straight-4": ((0.55, 0.28, -0.02), (0.64, -0.05, -0.08), "straight", 1.0),
    "far-1": ((0.89, 0.24, 0.0), (0.62, -0.04, 0.0), "far", 1.0),
    "far-2": ((0.90, 0.22, 0.08), (0.61, -0.05, 0.05), "far", 1.0),
    "far-3": ((0.88, 0.26, -0.1), (0.63, -0.03, -0.04), "far", 1.0),
    "difficult-angle-1": ((0.56, 0.30, np.radians(90.0)), (0.62, -0.04, 0.0), "difficult-angle", 1.0),
    "difficult-angle-2": ((0.55, 0.29, np.radians(-85.0)), (0.61, -0.05, 0.05), "difficult-angle", 1.0),
    "difficult-angle-3": ((0.57, 0.31, np.radians(80.0)), (0.63, -0.03, -0.05), "difficult-angle", 1.0),
}


def lying_leg_pose(x: float, y: float, yaw_rad: float) -> np.ndarray:
    """(4, 4) torso_from_leg of a leg lying on the table, its free end pointing at ``yaw_rad``."""
    pose = np.eye(4)
    pose[:3, :3] = rot_z(yaw_rad) @ _LYING_ROTATION
    pose[:3, 3] = (x, y, TABLE_TOP_Z_TORSO_M + LEG_HALF_M[0])
    return pose


def top_pose(x: float, y: float, yaw_rad: float) -> np.ndarray:
    """(4, 4) torso_from_top of the plate lying on the table (frame at the plate's centre)."""
    return pose_xyz_yaw(x, y, TABLE_TOP_Z_TORSO_M + TOP_HALF_M[2], yaw_rad)


def top_from_hole() -> np.ndarray:
    """(4, 4) hole frame in the top's frame: the hole centre on the upper surface, z up."""
    pose = np.eye(4)
    pose[:3, 3] = (HOLE_IN_TOP_M[0], HOLE_IN_TOP_M[1], TOP_HALF_M[2])
    return pose


def leg_from_tip() -> np.ndarray:
    """(4, 4) screw tip frame in the leg's frame: at the tip, z along the leg (towards its free end)."""
    pose = np.eye(4)
    pose[2, 3] = -(LEG_HALF_M[2] + SCREW_LENGTH_M)
    return pose


#: Joint anchors have their x axis along the thread axis (PhysX twists about x):
#: anchor_from_z_up maps the frames above (z along the axis) to x along the axis.
_X_ALONG_Z = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]).T


def screw_state(torso_from_top: np.ndarray, torso_from_leg: np.ndarray) -> tuple[float, float, float, float]:
    """The screw relative to the hole: (tip depth below the surface (m, > 0 inside), lateral
    offset of the tip from the hole axis (m), tilt of the leg from the axis (rad), twist of
    the leg about the axis (rad, in (-pi, pi]))."""
    hole_from_tip = np.linalg.inv(torso_from_top @ top_from_hole()) @ torso_from_leg @ leg_from_tip()
    depth = -float(hole_from_tip[2, 3])
    offset = float(np.hypot(hole_from_tip[0, 3], hole_from_tip[1, 3]))
    tilt = float(np.arccos(np.clip(hole_from_tip[2, 2], -1.0, 1.0)))
    # twist: swing-twist decomposition about z
    qx, qy, qz, qw = Rotation.from_matrix(hole_from_tip[:3, :3]).as_quat()
    twist = float(2.0 * np.arctan2(qz, qw))
    twist = float(wrap_near(twist))
    return depth, offset, tilt, twist


class JointWorldView(WorldView, Protocol):
    """A :class:`WorldView` that can join two objects (:meth:`sim.world.World.attach_joint`)."""

    def attach_joint(self, parent: str, child: str, *, parent_from_anchor: np.ndarray,
                     child_from_anchor: np.ndarray) -> object: ...

    def detach_joint(self, joint: object) -> None: ...

    @property
    def time_ns(self) -> int: ...


@register_task("assembly")
class AssemblyTask(Task):
    """See the module docstring."""

    version = 1

    # -------------------------------------------------------------- configurations

    def _config(self, name: str, layout: _Layout, *, seed: int | None) -> TaskConfig:
        (lx, ly, lyaw), (tx, ty, tyaw), family, speed = layout
        if family not in FAMILIES:
            raise TaskError(f"unknown assembly family '{family}' (known: {', '.join(FAMILIES)})")
        return TaskConfig(
            task=self.name,
            name=name,
            seed=seed,
            object_poses={"leg": lying_leg_pose(lx, ly, lyaw), "top": top_pose(tx, ty, tyaw)},
            params={"family": family, "leg_yaw_rad": float(lyaw)},
            teacher_speed=speed,
            arm="left",
        )

    def named_configurations(self) -> dict[str, TaskConfig]:
        return {name: self._config(name, layout, seed=None) for name, layout in _NAMED.items()}

    def configuration_sets(self) -> dict[str, tuple[str, ...]]:
        sets = super().configuration_sets()
        sets["demo"] = tuple(f"demo-{i}" for i in range(1, 9))
        for family in FAMILIES:
            sets[family] = tuple(n for n in _NAMED if n.startswith(f"{family}-") and n[len(family) + 1:].isdigit())
        sets["trials"] = sets["straight"] + sets["far"] + sets["difficult-angle"]
        return sets

    def sample(self, seed: int) -> TaskConfig:
        seed = int(seed)
        if seed < 0:
            raise TaskError(f"seed must be >= 0, got {seed}")
        family = FAMILIES[seed % len(FAMILIES)]
        rng = np.random.default_rng(seed)
        (x0, x1), (y0, y1), (a0, a1) = _LEG_RANGES[family]
        leg_yaw = float(rng.uniform(a0, a1))
        if family == "difficult-angle" and rng.uniform() < 0.5:
            leg_yaw = -leg_yaw
        leg = (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), leg_yaw)
        top = (float(rng.uniform(*TOP_X_M)), float(rng.uniform(*TOP_Y_M)), float(rng.uniform(*TOP_YAW_RAD)))
        return self._config(f"seed-{seed}", (leg, top, family, 1.0), seed=seed)

    # -------------------------------------------------------------- scene

    def objects(self, config: TaskConfig) -> list[ObjectSpec]:
        return [table_spec(x_min_m=TABLE_X_M[0], x_max_m=TABLE_X_M[1]), _top_spec(config.pose("top")),
                _leg_spec(config.pose("leg"))]

    def ground_truth_objects(self, config: TaskConfig) -> tuple[str, ...]:
        return ("leg", "top")

    # -------------------------------------------------------------- thread

    def initial_state(self, config: TaskConfig) -> dict:
        return {"joint": None, "twist_rad": 0.0, "twist_engage_rad": 0.0, "axial_engage_m": 0.0,
                "engagements": 0, "depth_m": 0.0, "leg_pose": None, "leg_stamp_ns": None,
                "leg_speed_m_s": None, "leg_spin_rad_s": None}

    def on_tick(self, world: WorldView, config: TaskConfig, state: dict) -> None:
        top, leg = world.object_pose("top"), world.object_pose("leg")
        self._track_leg_motion(_joint_world(world).time_ns, leg, state)
        depth, offset, tilt, twist = screw_state(top, leg)
        state["depth_m"] = depth
        joint = state["joint"]
        if joint is None:
            if depth >= ENGAGE_DEPTH_M and offset <= ENGAGE_RADIUS_M and tilt <= ENGAGE_TILT_RAD:
                self._engage(world, state, depth=depth, twist=twist)
            return
        step = wrap_near(twist - state["twist_last_rad"])
        state["twist_last_rad"] = twist
        state["twist_rad"] += step
        if depth < DISENGAGE_DEPTH_M or offset > 2.0 * ENGAGE_RADIUS_M:
            _joint_world(world).detach_joint(joint)
            state["joint"] = None
            logger.debug("thread disengaged at depth %.4f m", depth)
            return
        axial = state["axial_engage_m"] + THREAD_LEAD_M / (2.0 * np.pi) * (state["twist_rad"] - state["twist_engage_rad"])
        axial = float(np.clip(axial, -SCREW_LENGTH_M, 0.0))
        joint.set_drive_target(_anchor_pose(axial))

    @staticmethod
    def _track_leg_motion(stamp_ns: int, leg: np.ndarray, state: dict) -> None:
        """Leg speed (m/s) and spin (rad/s) from its pose change since the last tick (a jointed
        body's reported angular velocity lags its motion in PhysX, so the predicate uses these)."""
        previous, previous_ns = state["leg_pose"], state["leg_stamp_ns"]
        if previous is not None and stamp_ns > previous_ns:
            dt_s = (stamp_ns - previous_ns) * 1e-9
            state["leg_speed_m_s"] = float(np.linalg.norm(leg[:3, 3] - previous[:3, 3])) / dt_s
            spin = Rotation.from_matrix(leg[:3, :3] @ previous[:3, :3].T).magnitude()
            state["leg_spin_rad_s"] = float(spin) / dt_s
        state["leg_pose"], state["leg_stamp_ns"] = leg.copy(), stamp_ns

    def _engage(self, world: WorldView, state: dict, *, depth: float, twist: float) -> None:
        joint = _joint_world(world).attach_joint(
            "top", "leg", parent_from_anchor=top_from_hole() @ _X_ALONG_Z, child_from_anchor=leg_from_tip() @ _X_ALONG_Z
        )
        joint.set_limit_y(0.0, 0.0)
        joint.set_limit_z(0.0, 0.0)
        joint.set_limit_x(-SCREW_LENGTH_M, 0.05)
        joint.set_drive_property_x(THREAD_AXIAL_STIFFNESS, THREAD_AXIAL_DAMPING, THREAD_AXIAL_FORCE_LIMIT_N)
        joint.set_drive_property_swing(THREAD_SWING_STIFFNESS, THREAD_SWING_DAMPING)
        joint.set_drive_property_twist(0.0, THREAD_FRICTION_NMS)
        joint.set_drive_target(_anchor_pose(-depth))
        joint.set_drive_velocity_target(np.zeros(3), np.zeros(3))
        state.update(joint=joint, twist_rad=0.0, twist_last_rad=twist, twist_engage_rad=0.0, axial_engage_m=-depth,
                     engagements=state["engagements"] + 1)
        logger.debug("thread engaged at depth %.4f m", depth)

    # -------------------------------------------------------------- predicate

    def success(self, world: WorldView, config: TaskConfig) -> bool:
        top = world.object_pose("top")
        on_table = abs(top[2, 3] - (TABLE_TOP_Z_TORSO_M + TOP_HALF_M[2])) <= TOP_ON_TABLE_TOLERANCE_M and top[2, 2] >= np.cos(MAX_TILT_RAD)
        if not on_table:
            return False
        depth, offset, tilt, _twist = screw_state(top, world.object_pose("leg"))
        seated = depth >= SCREW_LENGTH_M - SEAT_TOLERANCE_M and offset <= MAX_AXIS_OFFSET_M
        linear, angular = world.object_velocity("leg")
        speed = float(np.linalg.norm(linear))
        spin = float(np.linalg.norm(angular))
        record = world.task_state
        if record.get("leg_speed_m_s") is not None:
            speed = max(speed, record["leg_speed_m_s"])
            spin = max(spin, record["leg_spin_rad_s"])
        still = speed <= MAX_RESTING_SPEED_M_S and spin <= MAX_RESTING_SPIN_RAD_S
        held = world.in_contact("leg", "gripper:left") or world.in_contact("leg", "gripper:right")
        return bool(seated and tilt <= MAX_TILT_RAD and still and not held)


def _joint_world(world: WorldView) -> JointWorldView:
    if not (hasattr(world, "attach_joint") and hasattr(world, "detach_joint")):
        raise TaskError("the assembly task's thread needs a world that can join objects (attach_joint/detach_joint)")
    return world  # type: ignore[return-value]


def _anchor_pose(axial_m: float) -> "object":
    """The joint's drive target: the tip anchor ``axial_m`` along the axis, aligned with it
    (the twist drive has no stiffness, so the target's twist is irrelevant; a twisted target
    made the swing drive unstable)."""
    import sapien

    return sapien.Pose([axial_m, 0.0, 0.0])


def _top_spec(pose: np.ndarray) -> ObjectSpec:
    """The plate as slabs around the hole (the table closes it from below), the hole's rim
    chamfered: a lower layer of four slabs around the 2 x 2 cm hole, an upper layer
    ``HOLE_CHAMFER_M`` thick around a hole that much wider, and in that band four boxes turned
    45 degrees about the rim's edges whose faces are the chamfer (the union is the plate with a
    45-degree lead-in; the four corners of the band keep a notch ``HOLE_CHAMFER_M`` square)."""
    hx, hy = HOLE_IN_TOP_M
    ax, ay, az = TOP_HALF_M
    c = HOLE_CHAMFER_M

    def slab(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> BoxPart:
        box = np.eye(4)
        box[:3, 3] = (0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1))
        return BoxPart((0.5 * (x1 - x0), 0.5 * (y1 - y0), 0.5 * (z1 - z0)), object_from_box=box)

    def ring(h: float, z0: float, z1: float) -> tuple[BoxPart, ...]:
        return (
            slab(-ax, hx - h, -ay, ay, z0, z1),  # robot side of the hole
            slab(hx + h, ax, -ay, ay, z0, z1),  # far side
            slab(hx - h, hx + h, -ay, hy - h, z0, z1),  # right of it
            slab(hx - h, hx + h, hy + h, ay, z0, z1),  # left of it
        )

    def wedge(outward: np.ndarray) -> BoxPart:
        """The chamfer of the rim edge on the ``outward`` side (a unit x or y direction)."""
        along = np.array([-outward[1], outward[0], 0.0])
        down_out = (outward + np.array([0.0, 0.0, -1.0])) / np.sqrt(2.0)  # into the material
        box = np.eye(4)
        box[:3, :3] = np.column_stack([along, down_out, np.cross(along, down_out)])  # right-handed
        side = c * np.sqrt(2.0)
        # the chamfer runs from (rim + c outward, surface) to (rim, surface - c); the box's
        # face lies on it and the box extends into the material by its own side
        mid_face = np.array([hx, hy, az]) + (HOLE_HALF_M + 0.5 * c) * outward + np.array([0.0, 0.0, -0.5 * c])
        box[:3, 3] = mid_face + 0.5 * side * down_out
        return BoxPart((HOLE_HALF_M, 0.5 * side, 0.5 * side), object_from_box=box)

    if c > 0:
        boxes = ring(HOLE_HALF_M, -az, az - c) + ring(HOLE_HALF_M + c, az - c, az) + tuple(
            wedge(np.array(d)) for d in ((-1.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 1.0, 0.0))
        )
    else:
        boxes = ring(HOLE_HALF_M, -az, az)
    markers = tuple(
        face_marker(marker_id=mid, size_m=TOP_MARKER_SIZE_M, face="+z", half_extents_m=TOP_HALF_M, offset_m=offset)
        for mid, offset in zip(TOP_MARKER_IDS, TOP_MARKER_OFFSETS_M, strict=True)
    )
    return ObjectSpec(name="top", boxes=boxes, color_rgba=TOP_COLOR, torso_from_object=pose, mass_kg=TOP_MASS_KG,
                      fiducials=markers)


def _leg_spec(pose: np.ndarray) -> ObjectSpec:
    screw = np.eye(4)
    screw[2, 3] = -(LEG_HALF_M[2] + SCREW_HALF_M[2])
    markers = tuple(
        # on the +x face, the face's y axis runs along the leg (+z)
        face_marker(marker_id=mid, size_m=LEG_MARKER_SIZE_M, face="+x", half_extents_m=LEG_HALF_M, offset_m=(0.0, along))
        for mid, along in zip(LEG_MARKER_IDS, LEG_MARKER_OFFSETS_M, strict=True)
    )
    return ObjectSpec(
        name="leg",
        boxes=(BoxPart(LEG_HALF_M), BoxPart(SCREW_HALF_M, object_from_box=screw, color_rgba=SCREW_COLOR, cylinder=True)),
        color_rgba=LEG_COLOR,
        torso_from_object=pose,
        mass_kg=LEG_MASS_KG,
        fiducials=markers,
    )
