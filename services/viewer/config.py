"""Viewer settings: where the Rerun recording goes."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, Field

from services.bus.config import BusConfig


class ViewerConfig(BaseModel):
    bus: BusConfig = Field(default_factory=BusConfig)
    save_path: Path | None = Field(default=None, description="write an .rrd file here (default logs/<session>.rrd)")
    serve_web: bool = Field(default=False, description="serve the web viewer on localhost")
    web_port: int = Field(default=9090, description="web viewer port when serving")
    connect_url: str | None = Field(default=None, description="stream to a running native viewer (rerun+http://...)")
    images: bool = Field(default=True, description="log camera frames (the heaviest part of a recording)")
