"""The planner's exception family: every user-facing planner failure is a `PlannerError`."""

from __future__ import annotations


class PlannerError(Exception):
    """Base class of every error raised by the planner's logic modules."""


class ReplayError(PlannerError):
    """The learned task cannot be replayed now (no segmentation, no eligible demonstration,
    an object never seen by perception); the message says why."""
