"""Viewer settings: where the Rerun recording goes, and what it draws."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, Field

from services.bus.config import BusConfig
from services.viewer.scene import DEFAULT_MARKER_MAP, DEFAULT_OBJECT_SHAPES


class ViewerConfig(BaseModel):
    bus: BusConfig = Field(default_factory=BusConfig)
    save_path: Path | None = Field(default=None, description="write an .rrd file here (default logs/<session>.rrd)")
    serve_web: bool = Field(default=False, description="serve the web viewer on localhost")
    web_port: int = Field(default=9090, description="web viewer port when serving")
    connect_url: str | None = Field(default=None, description="stream to a running native viewer (rerun+http://...)")
    images: bool = Field(default=True, description="log camera frames (the heaviest part of a recording)")
    robot: bool = Field(default=True, description="draw the PR2 from its URDF, posed from the robot state")
    robot_rate_hz: float = Field(default=25.0, gt=0, description="re-pose the robot at most this often (per second of sim time)")
    object_shapes: Path | None = Field(default=DEFAULT_OBJECT_SHAPES, description="object boxes (lfd markers --shapes)")
    marker_map: Path | None = Field(default=DEFAULT_MARKER_MAP, description="marker map, for the marker outlines (lfd markers)")
