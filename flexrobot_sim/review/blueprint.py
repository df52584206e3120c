"""Viewer layouts, so that `rerun out.rrd` opens ready to read.

Blueprints are per application id. A single run (and a live simulation) is RUN_APP with
`run_blueprint()`. A study file is STUDY_APP only (rerun's viewer turns one .rrd into one dataset,
and wants one application id per file): one recording per configuration's run, each holding the
study overview too, laid out by `study_blueprint()` as two tabs, "study" and "run". Views name
entity paths only, so one layout fits every run.
"""

from __future__ import annotations

import rerun.blueprint as rrb

from .plot2d import Axes2D

RUN_APP = "flexrobot_run"
STUDY_APP = "flexrobot_study"
TIMELINE = "sim_time"


def _plot2d(origin: str, name: str) -> rrb.Spatial2DView:
    (x0, x1), (y0, y1) = Axes2D((0.0, 1.0), (0.0, 1.0)).bounds()
    return rrb.Spatial2DView(origin=origin, name=name,
                             visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1]))


def _panels(time_state: str = "collapsed", side: str = "collapsed") -> list:
    return [rrb.BlueprintPanel(state=side), rrb.SelectionPanel(state="collapsed"),
            rrb.TimePanel(state=time_state, timeline=TIMELINE)]


def run_blueprint(*, live: bool = False, panels: str = "collapsed", fatigue_tab: str = "damage") -> rrb.Blueprint:
    """3D robot and the time series on top, the fatigue panel below (hidden while live).

    panels: state of the left panel (recordings and entity tree): "collapsed" for a single run,
    "expanded" where the recording list matters (the runs of a study). fatigue_tab: "damage" or
    "utilisation", the per-plane chart shown first."""
    layout = run_layout(live=live, fatigue_tab=fatigue_tab)
    return rrb.Blueprint(layout, *_panels("expanded" if live else "collapsed", panels))


def run_layout(*, live: bool = False, fatigue_tab: str = "damage", name: str | None = None) -> rrb.Container:
    """The run's container (see run_blueprint)."""
    robot = rrb.Spatial3DView(origin="robot", name="robot (deformation exaggerated, see overview)")
    motion = rrb.Tabs(
        rrb.TimeSeriesView(origin="series/joints", name="joint angles [deg]"),
        rrb.TimeSeriesView(origin="series/torque_nm", name="torques [N m]"),
    )
    ee = rrb.TimeSeriesView(origin="series/ee_error_mm", name="end-effector error [mm]")
    stress = rrb.Tabs(
        rrb.TimeSeriesView(origin="series/sigma_mpa", name="sigma at the critical points [MPa]"),
        rrb.TimeSeriesView(origin="series/tau_mpa", name="tau at the critical points [MPa]"),
    )
    elastic = rrb.Tabs(
        rrb.TimeSeriesView(origin="series/elastic_bending", name="elastic coordinates: bending"),
        rrb.TimeSeriesView(origin="series/elastic_torsion", name="elastic coordinates: torsion"),
    )
    top = rrb.Horizontal(robot, rrb.Vertical(motion, ee, stress, elastic), column_shares=[3, 4])
    text = rrb.Tabs(rrb.TextDocumentView(origin="fatigue/summary", name="lifetime"),
                    rrb.TextDocumentView(origin="overview", name="run"))
    if live:
        return rrb.Vertical(top, rrb.TextDocumentView(origin="overview", name="run"), row_shares=[5, 1],
                            name=name)
    fatigue = rrb.Horizontal(
        rrb.Tabs(rrb.BarChartView(origin="fatigue/damage_per_plane",
                                  name="damage per cutting angle (critical: red)"),
                 rrb.BarChartView(origin="fatigue/utilisation_per_plane",
                                  name="max sigma_a / sigma_D,a* per cutting angle (critical: red)"),
                 active_tab=1 if fatigue_tab == "utilisation" else 0),
        _plot2d("fatigue/rainflow", "rainflow matrix (critical plane)"),
        _plot2d("fatigue/haigh", "Haigh diagram with the counted cycles"),
        text,
    )
    return rrb.Vertical(top, fatigue, row_shares=[3, 2], name=name)


def study_layout(name: str | None = None) -> rrb.Container:
    """Pareto front and lifetimes left, configuration matrix and the results table right."""
    pareto = _plot2d("study/pareto", "Pareto front: J_osc over J_m (candidates red, chosen gold)")
    bars = _plot2d("study/lifetime_h", "estimated lifetime of the candidates (log10 h; required life: white)")
    matrix = _plot2d("study/configuration_matrix", "configuration matrix")
    table = rrb.Tabs(rrb.TextDocumentView(origin="study/summary", name="result"),
                     rrb.TextDocumentView(origin="study/results", name="results.csv"))
    return rrb.Horizontal(rrb.Vertical(pareto, bars, row_shares=[3, 2]),
                          rrb.Vertical(matrix, table, row_shares=[1, 1]), column_shares=[3, 2], name=name)


def study_blueprint(*, runs: bool = True) -> rrb.Blueprint:
    """Tab "study" (the overview) and, with runs, tab "run" (the selected recording's run); the left
    panel stays open: it lists the configurations' recordings."""
    study = study_layout(name="study")
    root = rrb.Tabs(study, run_layout(name="run"), active_tab=0) if runs else study
    return rrb.Blueprint(root, rrb.BlueprintPanel(state="expanded"), rrb.SelectionPanel(state="collapsed"),
                         rrb.TimePanel(state="collapsed" if runs else "hidden", timeline=TIMELINE))
