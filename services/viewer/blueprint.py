"""The layout of the Rerun view (a blueprint): what a person sees when they open a session.

Left: the 3D scene (the PR2, the table and objects perceived and true, tool traces, the
demonstration and the executor's plan) over the segmentation (lanes over sim time, and the
paper's Figure 5). Right: the head camera with the detected markers, the task automaton,
and tabs with the status, plots, events, logs and the automaton as a table.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from services.viewer.draw import TIMELINE
from services.viewer.robot import ROBOT_ENTITY

#: how much of the tool positions the 3D view shows behind the time cursor (s)
TRACE_SECONDS = 10.0


def blueprint(*, segmentation_tab: int = 0) -> rrb.Blueprint:
    """The layout; ``segmentation_tab`` 1 opens on Figure 5 instead of the lanes."""
    trace = rrb.VisibleTimeRanges(
        timeline=TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-TRACE_SECONDS),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    scene = rrb.Spatial3DView(
        name="PR2 and scene (torso frame)",
        origin="/",
        contents=["+ /world/**", f"+ /{ROBOT_ENTITY}/**", f"- /{ROBOT_ENTITY}/collision_geometries/**"],
        overrides={"/world/trace/left": trace, "/world/trace/right": trace},
    )
    segmentation = rrb.Tabs(
        rrb.StateTimelineView(name="segmentation over sim time (lanes per demonstration)", origin="/segmentation/lanes"),
        rrb.Spatial2DView(name="segmentation (the paper's Figure 5: s from each demonstration's start)", origin="/segmentation/figure"),
        active_tab=segmentation_tab,
    )
    camera = rrb.Spatial2DView(name="head camera, detected markers", origin="/world/camera/head")
    fsa = rrb.GraphView(name="task automaton (running node in orange)", origin="/fsa")
    tabs = rrb.Tabs(
        rrb.TextDocumentView(name="status", origin="/status/services"),
        rrb.TimeSeriesView(name="plots", origin="/plots"),
        rrb.TextLogView(name="events", origin="/events"),
        rrb.TextLogView(name="logs", origin="/logs"),
        rrb.TextDocumentView(name="automaton table", origin="/status/fsa"),
    )
    layout = rrb.Horizontal(
        rrb.Vertical(scene, segmentation, row_shares=[3, 1]),
        rrb.Vertical(camera, fsa, tabs, row_shares=[2, 2, 2]),
        column_shares=[3, 2],
    )
    return rrb.Blueprint(layout, rrb.TimePanel(timeline=TIMELINE), collapse_panels=False)
