"""The segmenter's exception family: every user-facing failure is a `SegmenterError`."""

from __future__ import annotations


class SegmenterError(Exception):
    """Base class of every error raised by the segmenter's logic modules."""


class InputDataError(SegmenterError, ValueError):
    """Input arrays or files are malformed (NaN/inf, wrong shape, too short, unreadable)."""


class ConfigError(SegmenterError, ValueError):
    """A sampler or preprocessing setting is inconsistent with the data."""


class LibraryError(SegmenterError):
    """A skill library file is malformed or does not match the data."""


class SegmentationCancelled(SegmenterError):
    """A segmentation was stopped before it finished (the service is shutting down)."""


class ClusterError(SegmenterError):
    """The chains could not run on the configured Dask cluster (unreachable scheduler, no
    workers, workers without this project or with other versions of it)."""
