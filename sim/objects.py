"""Object descriptions (compounds of boxes with fiducials) and their construction in SAPIEN.

An :class:`ObjectSpec` is pure data: boxes in the object frame, colour, mass (None: static),
fiducials, and the initial pose ``torso_from_object`` (4, 4). Tasks return specs; the world
builds them (:func:`build_object`).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import sapien

from sim.errors import TaskError
from sim.fiducials import Fiducial, face_marker, marker_quad_mesh, marker_texture

#: Mipmaps keep a minified marker texture from aliasing (a 30 mm marker covers ~20 px).
MARKER_MIPMAP_LEVELS = 1

logger = logging.getLogger(__name__)

#: (4, 4) rotation taking x onto z (and z onto -x): a SAPIEN cylinder's axis onto a box's z.
_X_ONTO_Z = np.array([[0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


@dataclass(frozen=True)
class BoxPart:
    """A box of an object: half extents (3,) in m, placed by ``object_from_box`` (4, 4).

    ``cylinder``: the physics and the render use the cylinder inscribed in the box instead (axis
    along the box's z, radius the smaller of its x and y half extents), a bolt, say; the
    viewers, which draw boxes, draw the box around it."""

    half_extents_m: tuple[float, float, float]
    object_from_box: np.ndarray = field(default_factory=lambda: np.eye(4))
    color_rgba: tuple[float, float, float, float] | None = None  # None: the object's colour
    collision: bool = True
    cylinder: bool = False

    def __post_init__(self) -> None:
        if len(self.half_extents_m) != 3 or min(self.half_extents_m) <= 0:
            raise TaskError(f"box half extents must be 3 positive lengths, got {self.half_extents_m}")

    @property
    def volume_m3(self) -> float:
        hx, hy, hz = self.half_extents_m
        if self.cylinder:
            return float(np.pi * min(hx, hy) ** 2 * 2.0 * hz)
        return 8.0 * hx * hy * hz


@dataclass(frozen=True)
class Decal:
    """A visual-only textured rectangle on an object (a label, a drawn outline).

    image_rgba: (H, W, 4) uint8, row 0 at the top. object_from_decal: (4, 4), the decal's z
    is its normal, image columns run along +x and rows along -y. size_m: (width, height).
    """

    image_rgba: np.ndarray
    object_from_decal: np.ndarray
    size_m: tuple[float, float]


def decal_mesh(decal: Decal, *, lift_m: float = 0.0005) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (4, 3), triangles (2, 3), normals (4, 3), uvs (4, 2) of a decal, object frame."""
    hw, hh = 0.5 * decal.size_m[0], 0.5 * decal.size_m[1]
    corners = np.array([[-hw, hh], [hw, hh], [hw, -hh], [-hw, -hh]])  # TL TR BR BL
    local = np.column_stack([corners, np.full(4, lift_m), np.ones(4)])
    pose = np.asarray(decal.object_from_decal, dtype=float)
    vertices = (pose @ local.T).T[:, :3]
    uvs = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    triangles = np.array([[0, 3, 2], [0, 2, 1]], dtype=np.uint32)
    normals = np.tile(pose[:3, 2], (4, 1))
    return vertices.astype(np.float32), triangles, normals.astype(np.float32), uvs.astype(np.float32)


@dataclass(frozen=True)
class ObjectSpec:
    """One rigid object.

    mass_kg: None for a static object (the table). fiducials: markers on its faces, ids unique
    in the scene. torso_from_object: (4, 4) initial pose in the torso frame. A static object
    may have no boxes when it is a print (markers, decals) on another object's surface: it
    has a pose perception can see and no physics.
    """

    name: str
    boxes: tuple[BoxPart, ...]
    color_rgba: tuple[float, float, float, float]
    torso_from_object: np.ndarray
    mass_kg: float | None = None
    fiducials: tuple[Fiducial, ...] = ()
    decals: tuple[Decal, ...] = ()
    #: Coulomb friction of this object's surfaces; None: the world's default.
    friction: float | None = None

    @property
    def is_static(self) -> bool:
        return self.mass_kg is None

    def __post_init__(self) -> None:
        if not self.boxes and not (self.is_static and (self.fiducials or self.decals)):
            raise TaskError(f"object '{self.name}' has no boxes (only a static print, markers or decals, may have none)")
        if self.mass_kg is not None and self.mass_kg <= 0:
            raise TaskError(f"object '{self.name}' mass must be > 0 kg, got {self.mass_kg}")
        if np.asarray(self.torso_from_object).shape != (4, 4):
            raise TaskError(f"object '{self.name}' pose must be (4, 4)")


def marked_box(
    *,
    name: str,
    half_extents_m: tuple[float, float, float],
    color_rgba: tuple[float, float, float, float],
    torso_from_object: np.ndarray,
    mass_kg: float,
    marker_ids: tuple[int, ...],
    marker_size_m: float,
    marker_faces: tuple[str, ...] = ("+z", "-x"),
    marker_offsets_m: tuple[tuple[float, float], ...] | None = None,
) -> ObjectSpec:
    """A dynamic single-box object with one ArUco marker per listed face.

    half_extents_m: (3,) box half extents (m). torso_from_object: (4, 4) initial pose.
    marker_ids[i] sits centred on face marker_faces[i] (default: the top face and the face
    towards the robot), shifted by marker_offsets_m[i] along that face's (x, y) axes (m;
    None: all centred). Every marker has the side ``marker_size_m`` (m).
    """
    offsets = marker_offsets_m if marker_offsets_m is not None else ((0.0, 0.0),) * len(marker_ids)
    if not len(marker_ids) == len(marker_faces) == len(offsets):
        raise TaskError(
            f"object '{name}': {len(marker_ids)} marker ids, {len(marker_faces)} faces and "
            f"{len(offsets)} offsets (one of each per marker)"
        )
    return ObjectSpec(
        name=name,
        boxes=(BoxPart(half_extents_m),),
        color_rgba=color_rgba,
        torso_from_object=torso_from_object,
        mass_kg=mass_kg,
        fiducials=tuple(
            face_marker(marker_id=marker_id, size_m=marker_size_m, face=face, half_extents_m=half_extents_m, offset_m=offset)
            for marker_id, face, offset in zip(marker_ids, marker_faces, offsets, strict=True)
        ),
    )


def check_unique_marker_ids(specs: list[ObjectSpec] | tuple[ObjectSpec, ...]) -> None:
    """Raise :class:`TaskError` if two markers of a scene share an id."""
    seen: dict[int, str] = {}
    for spec in specs:
        for fid in spec.fiducials:
            if fid.marker_id in seen:
                raise TaskError(f"marker id {fid.marker_id} used by both '{seen[fid.marker_id]}' and '{spec.name}'")
            seen[fid.marker_id] = spec.name


def _material(rgba: tuple[float, float, float, float]) -> sapien.render.RenderMaterial:
    return sapien.render.RenderMaterial(base_color=list(rgba), roughness=0.8, specular=0.2)


def build_object(
    scene: sapien.Scene,
    spec: ObjectSpec,
    *,
    world_from_torso: np.ndarray,
    friction: float,
    restitution: float = 0.0,
) -> sapien.Entity:
    """Create ``spec`` in ``scene`` (rigid dynamic, or static when it has no mass)."""
    builder = scene.create_actor_builder()
    builder.set_name(spec.name)
    mu = friction if spec.friction is None else float(spec.friction)
    material = sapien.physx.PhysxMaterial(mu, mu, restitution)
    volume_m3 = sum(b.volume_m3 for b in spec.boxes if b.collision)
    density_kg_m3 = 1000.0 if spec.is_static or volume_m3 <= 0 else float(spec.mass_kg) / volume_m3
    for box in spec.boxes:
        colour = _material(box.color_rgba or spec.color_rgba)
        if box.cylinder:
            # SAPIEN's cylinders run along their x axis: turn it onto the box's z
            pose = sapien.Pose(np.asarray(box.object_from_box, dtype=float) @ _X_ONTO_Z)
            radius_m, half_length_m = min(box.half_extents_m[:2]), box.half_extents_m[2]
            if box.collision:
                builder.add_cylinder_collision(pose=pose, radius=radius_m, half_length=half_length_m, material=material,
                                               density=density_kg_m3)
            builder.add_cylinder_visual(pose=pose, radius=radius_m, half_length=half_length_m, material=colour)
            continue
        pose = sapien.Pose(np.asarray(box.object_from_box, dtype=float))
        if box.collision:
            builder.add_box_collision(pose=pose, half_size=box.half_extents_m, material=material, density=density_kg_m3)
        builder.add_box_visual(pose=pose, half_size=box.half_extents_m, material=colour)
    if spec.is_static:
        builder.set_physx_body_type("static")
    else:
        builder.set_physx_body_type("dynamic")
    render = builder.build_render_component()
    for fid in spec.fiducials:
        vertices, triangles, normals, uvs = marker_quad_mesh(fid)
        texture = sapien.render.RenderTexture2D(
            marker_texture(fid.marker_id), "R8G8B8A8Unorm", mipmap_levels=MARKER_MIPMAP_LEVELS, filter_mode="linear"
        )
        quad_material = sapien.render.RenderMaterial(base_color=[1.0, 1.0, 1.0, 1.0], roughness=1.0)
        quad_material.set_base_color_texture(texture)
        render.attach(sapien.render.RenderShapeTriangleMesh(vertices, triangles, normals, uvs, quad_material))
    for decal in spec.decals:
        vertices, triangles, normals, uvs = decal_mesh(decal)
        image = np.ascontiguousarray(decal.image_rgba, dtype=np.uint8)
        texture = sapien.render.RenderTexture2D(image, "R8G8B8A8Unorm", filter_mode="linear")
        decal_material = sapien.render.RenderMaterial(base_color=[1.0, 1.0, 1.0, 1.0], roughness=1.0)
        decal_material.set_base_color_texture(texture)
        render.attach(sapien.render.RenderShapeTriangleMesh(vertices, triangles, normals, uvs, decal_material))
    physx = builder.build_physx_component()
    entity = sapien.Entity()
    entity.add_component(render)
    entity.add_component(physx)
    entity.name = spec.name
    entity.pose = sapien.Pose(world_from_torso @ np.asarray(spec.torso_from_object, dtype=float))
    scene.add_entity(entity)
    return entity
