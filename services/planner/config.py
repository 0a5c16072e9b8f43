"""Planner service settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from services.bus.config import BusConfig


class ReplayConfig(BaseModel):
    """Task replay with Algorithm 1 (paper 3.2.4)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_segment_samples: int = Field(
        default=3,
        ge=0,
        description=(
            "segments with fewer 10 Hz samples are dropped before choosing and replaying a demonstration: too short to fit a "
            "DMP on (3 is the DMP's minimum; 0 keeps every segment)"
        ),
    )
    include_corrections: bool = Field(
        default=False, description="corrections start mid-task, so they are not candidates for replaying the whole task"
    )
    skill_timeout_s: float = Field(
        default=120.0, gt=0, description="sim time a skill may take before the replay fails for want of an answer from the executor"
    )


class PlannerConfig(BaseModel):
    bus: BusConfig = Field(default_factory=BusConfig)
    replay: ReplayConfig = Field(default_factory=ReplayConfig)
