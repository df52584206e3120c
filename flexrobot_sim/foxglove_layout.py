"""The Foxglove layout shipped as config/foxglove_layout.json: the deformed arm in a 3D panel, the
stresses, the fatigue damage and the lifetime as plots, and the diagnostics summary.

Built with the foxglove-sdk's typed layout classes (foxglove.layouts), so the file follows the
app's layout schema; `python -m flexrobot_sim.foxglove_layout` rewrites it, and test_bridge checks
that the shipped file is what this module builds. The plot channels are positions in the streams
(topics.py): stress ``<point>.sigma`` at 2 k and ``.tau`` at 2 k + 1, five fatigue values per point,
LIFETIME_CHANNELS in order; the labels name the shipped robot's points (config/robot.yaml), a
robot with other points shows its own first ones under these labels.
"""

import json
import sys

from flexrobot_common import topics
from flexrobot_common.paths import config_file

# the first stress points of the shipped robot (link1's root corners), as the labels name them
SHIPPED_POINTS = ("link1.root.c1", "link1.root.c2", "link1.root.c3", "link1.root.c4")


def layout_json() -> str:
    """The layout as the JSON text Foxglove imports (Layouts -> Import from file)."""
    import foxglove.layouts as fl  # why: the SDK's layout types load its Rust extension

    arm = fl.ThreeDeePanel(title="Deformed arm (markers)", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world", follow_mode="follow-none",
        camera_state=fl.ThreeDeeCameraState(distance=4.0, perspective=True, phi=60.0, theta_offset=45.0,
                                            target=(0.6, 0.0, 0.5)),
        topics={topics.ARM_MARKERS: fl.BaseRendererRosMarkerTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(visible=True)}))
    n_fat = len(topics.FATIGUE_SUFFIXES)
    stress = fl.PlotPanel(title="Root stresses sigma (Pa), first sample of each batch", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topics.STRESS}.points[0].positions[{2 * k}]", label=f"{p} sigma")
               for k, p in enumerate(SHIPPED_POINTS)], show_legend=True))
    damage = fl.PlotPanel(title="Fatigue damage per task cycle (fatigue_node)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topics.FATIGUE}.points[0].positions[{n_fat * k}]", label=f"{p} damage")
               for k, p in enumerate(SHIPPED_POINTS)], show_legend=True))
    life = fl.PlotPanel(title="Lifetime (lifetime_monitor)", config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{topics.LIFETIME}.points[0].positions[{k}]", label=name)
               for k, name in enumerate(topics.LIFETIME_CHANNELS) if name in ("consumed_fraction", "damage_max")],
        show_legend=True))
    diag = fl.DiagnosticsSummaryPanel(title="Diagnostics", config=fl.DiagnosticsSummaryConfig(
        topic_to_render=topics.DIAGNOSTICS, sort_by_level=True))
    plots = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=stress), fl.SplitItem(content=damage),
                                                         fl.SplitItem(content=life)])
    right = fl.SplitContainer(direction="column", items=[fl.SplitItem(proportion=3, content=plots),
                                                         fl.SplitItem(proportion=1, content=diag)])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=arm), fl.SplitItem(proportion=2, content=right)]))
    return layout.to_json()


def main() -> int:
    text = json.dumps(json.loads(layout_json()), indent=2)       # (readable in review; the same content)
    config_file("foxglove_layout.json").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
