"""Segmenter service settings: the sampler, preprocessing and frame detection in one place."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from services.bus.config import BusConfig
from services.segmenter.bparhmm.config import SamplerConfig


class FrameConfig(BaseModel):
    model_config = ConfigDict(frozen=True)

    threshold_m: float = Field(default=0.05, gt=0, description="cluster radius of segment end points in one frame (paper scale: cm)")
    min_cluster: int = Field(default=2, ge=1, description="smallest cluster kept; 2 drops singletons as the paper does")
    tighter_by_m: float = Field(
        default=0.005, ge=0,
        description="among equally large clusters of a segment in several frames, a later frame wins only when its cluster's "
        "spread (RMS distance to the mean, m) is smaller than an earlier one's by more than this",
    )  # fmt: skip
    correction_nearest_m: float = Field(
        default=0.15, ge=0,
        description="a correction's segment that no cluster frames (a motion shown once: nothing to cluster with) is framed in "
        "the object its end point is nearest to, when that is within this distance (m) of the object's origin, else the torso",
    )  # fmt: skip
    grasp_split_m: float = Field(
        default=0.0, ge=0,
        description="a segment in which the gripper closes with the tool at rest and the tool then travels farther than this (m) "
        "is cut where the closing ends, the part after the grasp a skill of its own (its label's 'after a grasp' twin): the "
        "approach and the grasp are about the object grasped, the carry about where it goes (docs/algorithms.md 4; 0: off)",
    )  # fmt: skip


class PreprocessConfig(BaseModel):
    model_config = ConfigDict(frozen=True)

    rate_hz: float = Field(default=10.0, gt=0, description="segmentation rate, the paper's 10 Hz")
    idle_speed_m_s: float = Field(default=0.005, ge=0, description="below this tool speed a step may be idle")
    idle_gripper_m_s: float = Field(default=0.002, ge=0, description="... if the gripper also moves slower than this")
    idle_angular_rad_s: float = Field(
        default=0.05, ge=0, description="... and the hand also turns slower than this (a wrist screwing in place is not idle)"
    )
    idle_min_s: float = Field(default=0.5, ge=0, description="only idle stretches at least this long are removed")
    smooth_sigma_samples: float = Field(
        default=1.0,
        ge=0,
        description=(
            "Gaussian smoothing of the 10 Hz streams (std, samples), as the paper smoothed them: tracking jitter in dims "
            "that barely move would otherwise be scaled up to unit first-difference variance and dominate the AR fit (0: off)"
        ),
    )
    min_stream_steps: int = Field(default=3, ge=1, description="single-arm stretches shorter than this after cleaning are dropped")
    orientation: Literal["quaternion", "rotation_vector"] = Field(
        default="quaternion",
        description=(
            "how the tool's orientation enters the segmentation: 'rotation_vector' (3 channels, rad, torso frame): the "
            "rotation from the arm's orientation at the demonstration's start, unwrapped along time, so a turn about "
            "one axis is one channel growing linearly, however far it turns; 'quaternion' (the default): the raw "
            "components (4). 'rotation_vector' recognises more of pick-place's phases (docs/algorithms.md section 2), "
            "but puts a short pause label between every two skills, which the FSA cannot yet tell apart (same section)"
        ),
    )
    orientation_floor_rad: float = Field(
        default=0.02, ge=0,
        description=(
            "rotation-vector features: principal axes of the arm's pooled rotation vectors whose standard deviation is "
            "below this (rad) carry only the tracking's jitter and are left out (a channel of noise adds no information "
            "but enlarges every skill's AR model; two such channels of 1 mrad made a constructed set of two skills one); "
            "0 keeps all three"
        ),
    )
    normalisation: Literal["first_difference", "rigid_body"] = Field(
        default="first_difference",
        description=(
            "'first_difference' (the paper's): every channel scaled to unit first-difference variance, pooled over the "
            "arm's streams (a channel that barely moves is scaled up to the others); 'rigid_body': the position "
            "channels share one scale (their pooled RMS first difference) and a rotation counts as the displacement it "
            "causes at orientation_lever_m from the tool frame, on the same scale; the gripper keeps its own"
        ),
    )
    orientation_lever_m: float = Field(
        default=0.1, gt=0,
        description="'rigid_body': a rotation of 1 rad weighs as much as a translation of this many metres (a gripper's length)",
    )


class SegmenterConfig(BaseModel):
    bus: BusConfig = Field(default_factory=BusConfig)
    sampler: SamplerConfig = Field(
        default_factory=lambda: SamplerConfig(chains=10, iterations=1000, sigma_prior="niekum", nu0_extra=4.0),
        description="BP-AR-HMM settings for robot demonstrations: the robotics adaptation's IW scale "
        "(5 x diag cov of the first differences) with nu0 = D + 4 (its advice against over-segmenting); "
        "the paper's 10 chains x 1000 sweeps (requests may override)",
    )
    preprocess: PreprocessConfig = Field(default_factory=PreprocessConfig)
    frames: FrameConfig = Field(default_factory=FrameConfig)
    min_segment_samples: int = Field(default=3, ge=1, description="shorter runs are absorbed into a neighbouring skill")
    chain_choice: Literal["framed", "log_prob"] = Field(
        default="log_prob",
        description=(
            "which of the chains is kept: 'framed', the one whose segments have a coordinate frame for the largest share of "
            "the samples, the highest joint log probability among those (a skill takes place in a frame, paper 3.2.3, and "
            "Algorithm 1 replays only fully framed demonstrations; the joint log probability sees the motion, not the "
            "objects); 'log_prob', the highest joint log probability (the paper's)"
        ),
    )
    seed: int = Field(default=0, description="run seed when a request gives none; logged with the result")
    progress_steps: int = Field(default=10, ge=1, description="progress messages per segmentation (deterministic points)")
