"""The Foxglove layout for a recorded session: ``deploy/foxglove-layout.json``.

    python -m tools.foxglove_layout [--out FILE]     # write it (default deploy/foxglove-layout.json)
    python -m tools.foxglove_layout --check          # exit 1 when the file differs from this code

Built with ``foxglove-sdk``'s own layout types (:mod:`foxglove.layouts`), over the recorder's
Foxglove channels (:data:`schemas.foxglove.FOXGLOVE_CHANNELS`) and the robot-state topic:

- left, a 3D panel in the torso frame: the table, the perceived objects and the true ones
  (``SceneUpdate``), the tool poses, every transform (objects, camera) and the camera frustum;
- right, top: the head camera (``CompressedImage`` with its ``CameraCalibration``);
- right, middle: both grippers' openings over time, m (``RobotState.<arm>.gripper_opening_m``);
- right, bottom: the log lines (``Log``) of every process.

In Foxglove: open the session's MCAP, then Layouts > Import from file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from schemas import foxglove as fg
from schemas.topics import ROBOT_STATE

DEPLOYED_LAYOUT = Path("deploy") / "foxglove-layout.json"


def gripper_path(arm: str) -> str:
    """Foxglove message path of one arm's measured gripper opening (a topic without a leading slash)."""
    return f"{ROBOT_STATE.key}.{arm}.gripper_opening_m"


def layout() -> fl.Layout:
    scene = fl.ThreeDeePanel(
        title="scene (torso frame)",
        config=fl.ThreeDeeConfig(
            follow_tf=fg.TORSO_FRAME,
            camera_state=fl.ThreeDeeCameraState(distance=2.5, phi=55.0, theta_offset=200.0, target=(0.5, 0.0, -0.2), perspective=True),
            layers={"grid": fl.BaseRendererGridLayerSettings(frame_id=fg.TORSO_FRAME, size=4.0, divisions=40, position=(0.0, 0.0, -0.75))},
            topics={
                fg.TABLE_SCENE_CHANNEL: fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                fg.OBJECTS_SCENE_CHANNEL: fl.BaseRendererSceneUpdateTopicSettings(visible=True, show_outlines=True),
                fg.GROUND_TRUTH_SCENE_CHANNEL: fl.BaseRendererSceneUpdateTopicSettings(visible=True, show_outlines=True),
                fg.LEFT_TOOL_CHANNEL: fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=1.0),
                fg.RIGHT_TOOL_CHANNEL: fl.BaseRendererPoseTopicSettings(visible=True, type="axis", axis_scale=1.0),
                fg.CAMERA_CALIBRATION_CHANNEL: fl.BaseRendererCameraTopicSettings(visible=True, distance=0.3),
            },
        ),
    )
    camera = fl.ImagePanel(
        title="head camera",
        config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic=fg.CAMERA_IMAGE_CHANNEL, calibration_topic=fg.CAMERA_CALIBRATION_CHANNEL)),
    )
    grippers = fl.PlotPanel(
        title="gripper openings, m",
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=gripper_path(arm), label=f"{arm} gripper, m") for arm in ("left", "right")],
            y_axis_label="opening, m",
            show_legend=True,
        ),
    )
    logs = fl.LogPanel(title="log lines", config=fl.LogConfig(topic_to_render=fg.LOG_CHANNEL, min_log_level=1, show_name=True))
    right = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(proportion=2, content=camera), fl.SplitItem(proportion=1, content=grippers), fl.SplitItem(proportion=1, content=logs)],
    )
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=right)]))


def layout_text() -> str:
    """The layout as the file holds it: the SDK's JSON, indented and key-sorted (stable diffs)."""
    return json.dumps(json.loads(layout().to_json()), indent=1, sort_keys=True) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.foxglove_layout", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=DEPLOYED_LAYOUT, help=f"file to write (default {DEPLOYED_LAYOUT})")
    parser.add_argument("--check", action="store_true", help="compare instead of writing; exit 1 when they differ")
    args = parser.parse_args(argv)
    text = layout_text()
    if args.check:
        current = args.out.read_text() if args.out.exists() else ""
        if current != text:
            print(f"{args.out} is out of date: regenerate it with `python -m tools.foxglove_layout`", file=sys.stderr)
            return 1
        return 0
    args.out.write_text(text)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
