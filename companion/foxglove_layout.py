"""The default Foxglove layout of the companion's channels (``configs/foxglove/layout.json``).

What it is for: a person opening the live view (``foxglove.enabled``) or a run's ``run.mcap`` in Foxglove imports
this layout and sees, without set-up: a 3D scene in the ENU ``world`` frame following the vehicle (map blocks,
world objects, planned path, reference, flown track, the camera frustum), the left camera, altitude / speed and
tracking error against e_max over time, the companion's log, and the executive's intentions.  Built with the
SDK's own layout model (``foxglove.layouts``) so the JSON is what Foxglove reads; the shipped file is this
function's output (``python -m companion.foxglove_layout > configs/foxglove/layout.json``; a test keeps them
equal).  Topics: ``companion/foxglove_view.py``.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from companion.viz import FRAME_BODY, FRAME_WORLD


def default_layout() -> fl.Layout:
    scene = fl.SplitItem(proportion=3, content=fl.ThreeDeePanel(title="scene", config=fl.ThreeDeeConfig(
        follow_tf=FRAME_BODY, follow_mode="follow-position", fixed_frame=FRAME_WORLD,
        topics={
            "/map/occupied": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/world/objects": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/planner/path": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/vehicle/reference": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/vehicle/track": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            "/vehicle/pose": fl.BaseRendererPoseTopicSettings(visible=True, type="arrow", color="#d62728"),
            "/camera/left/compressed": fl.BaseRendererImageTopicSettings(
                visible=False, camera_info_topic="/camera/left/calibration"),
        })))
    image = fl.SplitItem(proportion=2, content=fl.ImagePanel(title="left camera", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic="/camera/left/compressed",
                                      calibration_topic="/camera/left/calibration"))))
    height = fl.SplitItem(content=fl.PlotPanel(title="height and speed", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value="/vehicle/state.height_m", label="height (m)"),
               fl.PlotSeries(value="/vehicle/state.speed_m_s", label="speed (m/s)")],
        show_legend=True)))
    tracking = fl.SplitItem(content=fl.PlotPanel(title="tracking error against e_max", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value="/control.tracking_error_m", label="tracking error (m)"),
               fl.PlotSeries(value="/control.e_max_m", label="e_max of the active profile (m)")],
        show_legend=True)))
    logs = fl.SplitItem(content=fl.LogPanel(title="companion log", config=fl.LogConfig(topic_to_render="/log")))
    intentions = fl.SplitItem(content=fl.RawMessagesPanel(title="intentions", config=fl.RawMessagesConfig(
        topic_path="/executive/intentions", expansion="all")))
    right = fl.SplitItem(proportion=2, content=fl.SplitContainer(direction="column", items=[
        image, height, tracking]))
    bottom = fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="row", items=[logs, intentions]))
    top = fl.SplitItem(proportion=3, content=fl.SplitContainer(direction="row", items=[scene, right]))
    return fl.Layout(content=fl.SplitContainer(direction="column", items=[top, bottom]))


def layout_json() -> str:
    """The layout as the shipped file holds it (indented JSON)."""
    return json.dumps(json.loads(default_layout().to_json()), indent=1) + "\n"


if __name__ == "__main__":
    print(layout_json(), end="")
