"""Typed configuration of the recorder."""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from services.bus.config import BusConfig

_SAFE_SESSION = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,127}$")

#: the object shapes a deployment ships (relative to the working directory): `lfd markers --shapes`
DEFAULT_OBJECT_SHAPES = Path("deploy") / "object-shapes.json"

#: the longest flush period allowed, s: the recorder's promise that a SIGKILL loses at most
#: about the last second of what was published
FLUSH_PERIOD_MAX_S = 1.0


class RecorderConfig(BaseModel):
    """Where and how the recorder writes MCAP files.

    The session id comes from the bus configuration (``--session`` / ``$LFD_SESSION``): it names
    the file, ``<output_dir>/<session>.mcap``, rotated to ``<session>.001.mcap``, ...
    """

    model_config = ConfigDict(extra="forbid")

    bus: BusConfig = Field(default_factory=BusConfig, description="how to join the bus")
    output_dir: Path = Field(
        default_factory=lambda: Path(os.environ.get("LFD_LOG_DIR", "logs")),
        description="folder for the MCAP files (created if missing); $LFD_LOG_DIR overrides ./logs",
    )
    rotate_size_mb: float = Field(
        default=512.0, gt=0, description="start a new file once the current one exceeds this size, MB (10^6 bytes)"
    )
    flush_period_s: float = Field(
        default=0.5,
        gt=0,
        le=FLUSH_PERIOD_MAX_S,
        description="close the open chunk and hand it to the OS at least this often, so a SIGKILL loses at most ~1 s",
    )
    compression: Literal["zstd", "lz4", "none"] = Field(default="zstd", description="chunk compression")
    chunk_size_bytes: int = Field(
        default=1024 * 1024, ge=4096, description="close a chunk once its uncompressed size exceeds this, bytes"
    )
    foxglove: bool = Field(
        default=True,
        description="also write Foxglove's well-known messages (poses, camera, scene, logs) on extra channels",
    )
    object_shapes: Path | None = Field(
        default=None,
        description="object boxes for the Foxglove scene (`lfd markers --shapes`); None: "
        f"{DEFAULT_OBJECT_SHAPES} when it exists, else objects are drawn as grey cubes",
    )

    @field_validator("bus")
    @classmethod
    def _session_is_a_file_name(cls, bus: BusConfig) -> BusConfig:
        if not _SAFE_SESSION.match(bus.session_id):
            raise ValueError(
                f"session id {bus.session_id!r} cannot name a file: use letters, digits, '.', '_' or '-' "
                "(starting with a letter or digit, at most 128 characters)"
            )
        return bus

    @property
    def session_id(self) -> str:
        return self.bus.session_id

    @property
    def rotate_size_bytes(self) -> int:
        return int(self.rotate_size_mb * 1e6)
