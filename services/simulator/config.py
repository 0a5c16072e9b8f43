"""Simulator service settings."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from services.bus.config import BusConfig


class SimulatorConfig(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True)

    bus: BusConfig = Field(default_factory=BusConfig)
    task: str | None = Field(default="pick-place", description="task loaded at start (None: wait for a reset)")
    config: str | None = Field(default=None, description="named configuration of the task at start")
    seed: int | None = Field(default=None, description="sampler seed of the task at start (if no config)")
    mode: Literal["realtime", "fast", "lockstep"] = Field(
        default="realtime",
        description="realtime: paced to the wall clock; fast: as fast as possible; lockstep: each tick waits "
        "for the executor's command answering the state just published (reproducible runs)",
    )
    paused: bool = Field(default=False, description="start paused: publish the first tick, then wait for `step` or `resume`")
    gripper_squeeze_rad: float | None = Field(
        default=None, gt=0, le=0.05,
        description="how far past the measured finger angle a closing gripper is driven (its grip force); None: sim.config's 0.003",
    )
    arm_stiffness_scale: float | None = Field(
        default=None, gt=0, le=10,
        description="the arms' joint stiffness times this (damping times its square root, the same damping ratio); a soft arm "
        "presses less hard when blocked (the real PR2's arm gains are about a tenth of sim.config's); None: sim.config's gains",
    )
    camera_rate_hz: float = Field(default=5.0, ge=0, description="head camera frames per second of sim time (0: off)")
    color_encoding: Literal["png", "jpeg"] = Field(default="png", description="png is lossless (marker corners stay sharp)")
    ground_truth_rate_hz: float = Field(default=5.0, ge=0, description="evaluation topic rate, per second of sim time (0: off)")
    first_tick_wait_s: float = Field(
        default=2.0, ge=0, description="wall time to wait for a robot-state subscriber before the first tick (Zenoh drops earlier puts)"
    )
    lockstep_resend_s: float = Field(
        default=0.5,
        gt=0,
        description="lockstep: re-announce the clock after waiting this long (wall) for the executor's answer, "
        "so an executor that joins late, or whose answer was lost, learns the tick and the mode",
    )
    lockstep_warn_s: float = Field(default=5.0, gt=0, description="warn when lockstep has waited this long for a command")
