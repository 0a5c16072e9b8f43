"""Geometry primitives. Quaternions are (x, y, z, w), Hamilton convention, as in ROS and scipy."""

from __future__ import annotations

import math

from pydantic import BaseModel, ConfigDict, Field


class Vector3(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0

    def as_list(self) -> list[float]:
        return [self.x, self.y, self.z]


class Quaternion(BaseModel):
    model_config = ConfigDict(extra="forbid")
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 1.0

    def as_list(self) -> list[float]:
        """(x, y, z, w)"""
        return [self.x, self.y, self.z, self.w]

    def norm(self) -> float:
        return math.sqrt(self.x**2 + self.y**2 + self.z**2 + self.w**2)


class Pose(BaseModel):
    """A rigid transform ``parent_from_child``: position in metres, orientation as a unit quaternion."""

    model_config = ConfigDict(extra="forbid")
    position: Vector3 = Field(default_factory=Vector3)
    orientation: Quaternion = Field(default_factory=Quaternion)

    @classmethod
    def from_list(cls, values: list[float] | tuple[float, ...]) -> "Pose":
        """From ``[x, y, z, qx, qy, qz, qw]``."""
        if len(values) != 7:
            raise ValueError(f"a pose needs 7 numbers (x y z qx qy qz qw), got {len(values)}")
        x, y, z, qx, qy, qz, qw = (float(v) for v in values)
        return cls(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))

    def as_list(self) -> list[float]:
        """``[x, y, z, qx, qy, qz, qw]``"""
        return self.position.as_list() + self.orientation.as_list()
