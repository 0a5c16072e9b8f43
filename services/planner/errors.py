"""The planner's exception family: every user-facing planner failure is a `PlannerError`."""

from __future__ import annotations


class PlannerError(Exception):
    """Base class of every error raised by the planner's logic modules."""


class ReplayError(PlannerError):
    """The learned task cannot be replayed now (no segmentation, no eligible demonstration,
    an object never seen by perception); the message says why."""


class FsaError(PlannerError):
    """An FSA cannot be built or executed from these data (no segments, no observation of a
    needed object, no executable exemplar at a node); the message says why."""
