"""Planner service settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from schemas.messages import SequencingMethod
from services.bus.config import BusConfig
from services.planner.fsa.observation import FeatureConfig
from services.planner.grip import HeldAimConfig


class FsaConfig(BaseModel):
    """Learning the FSA (paper 4.2.2, docs/algorithms.md section 8)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    alpha: float = Field(default=0.05, gt=0, lt=1, description="significance level of the segment-length KS test of node splitting (the paper's 0.05)")
    max_partitions: int = Field(
        default=1 << 16, ge=1, description="parent partitions examined per node (all of them up to 17 parents): bounds the cost of one node"
    )
    features: FeatureConfig = Field(default_factory=FeatureConfig, description="scales of the observation feature space")
    exemplar_tie: float = Field(
        default=1.0, ge=0,
        description=(
            "feature units (1 = 5 cm of a tool or an object with the default scales): exemplars whose first observation is "
            "this close to the nearest one's count as equally near, and one its demonstration moved on after is preferred "
            "to one it repeated (docs/algorithms.md section 8.5); 0 turns the preference off"
        ),
    )  # fmt: skip
    require_framed: bool = Field(
        default=True,
        description=(
            "leave out demonstrations with a segment without a frame, as Algorithm 1 does (a path through it could not be run "
            "in a new configuration), unless none is fully framed"
        ),
    )


class ReplayConfig(BaseModel):
    """Task replay: Algorithm 1 (paper 3.2.4) and the FSA's Algorithm 2, step 5 (paper 4.2.3)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    default_method: SequencingMethod = Field(
        default="sequence",
        description=(
            "how a replay_task without a method is sequenced; 'sequence' (Algorithm 1) is what such an event meant before "
            "schema 1.2, so sessions recorded then replay into the planner unchanged"
        ),
    )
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
    retry_refused: bool = Field(
        default=True,
        description=(
            "a skill the executor refuses (nothing commanded: e.g. its goal out of reach) is replaced by the next-nearest "
            "runnable exemplar of the same node that entered it along the same edge (the fsa-* methods); false: a refusal "
            "fails the replay, as it does for sequence and asm"
        ),
    )
    max_steps: int = Field(default=40, ge=1, description="skills one replay may run before it stops (FSA loops are allowed up to this)")
    max_node_repeats: int = Field(
        default=3,
        ge=1,
        description="times one node may run in a row: a policy that keeps choosing the same node makes no progress and is stopped",
    )
    max_replay_s: float = Field(default=600.0, gt=0, description="sim time one replay may take before it stops")
    observation_timeout_s: float = Field(
        default=10.0, gt=0, description="sim time a decision waits for a robot state and object poses stamped at or after its moment"
    )
    fsa: FsaConfig = Field(default_factory=FsaConfig)
    held_aim: HeldAimConfig = Field(
        default_factory=HeldAimConfig, description="aim a carried object rather than the tool (docs/algorithms.md section 8.12); off by default"
    )


class PlannerConfig(BaseModel):
    bus: BusConfig = Field(default_factory=BusConfig)
    replay: ReplayConfig = Field(default_factory=ReplayConfig)
