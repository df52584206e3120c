"""Live streaming to a rerun viewer while a simulation or a study runs (`--rerun [ADDR]`).

Simulation (flexrobot simulate --rerun), with chunks from flexrobot_sim.simulate.stream():

    live = LiveLogger(args.rerun, robot=robot) if args.rerun else None
    for chunk in stream(robot, chunk_s=0.1, cycles=cycles): ...; live and live.log(chunk)
    live and live.close()

Study (flexrobot study --rerun), from the runner's result callbacks:

    live = LiveStudyLogger(args.rerun, m0_kg=m0) if args.rerun else None
    ... on each committed configuration row: live and live.configuration(row)
    ... on each committed fatigue row: live and live.fatigue(row)
    live and live.close(out_dir)      # the complete overview from DIR/results.csv at the end

`add_rerun_argument(parser)` adds the option both commands share: ``--rerun`` alone spawns a viewer,
``--rerun ADDR`` streams to a running one (PORT, HOST:PORT or rerun+http://HOST:PORT/proxy).
The recordings use the same entity paths and layouts as `flexrobot review`.
"""

from __future__ import annotations

import math
from collections import deque
from pathlib import Path

import numpy as np

from flexrobot_sim.dynamics.model import build_model
from flexrobot_sim.study.pareto import pareto_mask

from .reader import run_from_result

# rerun, numpy and the review modules are imported where used: the subcommands' register() imports
# this module for add_rerun_argument, and `flexrobot --help` must stay quick.

SPAWN = "spawn"


def add_rerun_argument(parser) -> None:
    """The shared --rerun [ADDR] option (dest `rerun`: None, "spawn" or an address)."""
    parser.add_argument("--rerun", nargs="?", const=SPAWN, default=None, metavar="ADDR",
                        help="stream live to a rerun viewer: alone, spawn one; with ADDR (PORT, HOST:PORT or "
                        "rerun+http://HOST:PORT/proxy), connect to a running viewer")


def _target_url(target: str) -> str:
    from . import sinks  # why: sinks loads rerun; this module must stay light

    if target == SPAWN:
        return sinks.spawn_viewer()
    url = sinks.grpc_url(target)
    sinks.check_viewer(url)          # nobody listening: one line now, not a hang at the first flush
    return url


class LiveLogger:
    """Streams SimResult chunks of one run: time series, the deformed robot in 3D, EE trail.

    target: "spawn" or a viewer address; save: also write the stream to this .rrd file;
    robot: the Robot (for the 3D view; default: rebuilt from the first chunk's robot_yaml);
    exaggeration: fixed factor (default: chosen from the first chunk that deforms, then kept);
    trail_s: seconds of end-effector path shown behind the robot."""

    def __init__(self, target: str = SPAWN, *, name: str = "simulation", robot=None, save=None,
                 exaggeration: float | None = None, frame_rate_hz: float = 25.0, trail_s: float = 3.0):
        import rerun as rr  # why: rerun (the viewer SDK, ~1 s) loads only when a review runs

        from . import sinks  # why: sinks loads rerun; this module must stay light
        from .blueprint import RUN_APP, run_blueprint

        self.rec = sinks.new_recording(RUN_APP, name)
        sinks.attach(self.rec, path=Path(save) if save is not None else None,
                     url=None if target is None else _target_url(target), blueprint=run_blueprint(live=True))
        self.rec.log("robot", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.model = None
        if robot is not None:
            self.model = build_model(robot)
        self.exaggeration = exaggeration
        self.frame_rate_hz = float(frame_rate_hz)
        self.trail_s = float(trail_s)
        self._trail: deque = deque()
        self.chunks = 0
        self.samples = 0
        self.t_s = 0.0
        self.note = ""

    def log(self, chunk) -> None:
        """Log one chunk (a SimResult of consecutive samples)."""
        # why: run_view loads matplotlib and rerun; this module must stay light
        from .run_view import RunSummary, log_time_series
        from .shape3d import deformed_frames, ee_positions, frame_indices, log_ee, log_frames, robot_model

        run = run_from_result(chunk)
        summary = RunSummary()
        log_time_series(self.rec, run, summary)
        ee = ee_positions(run)
        trail = None
        if ee is not None:
            t, des, act = ee
            idx = frame_indices(t, self.frame_rate_hz)
            self._trail.extend(zip(t[idx], des[idx], act[idx], strict=True))
            while self._trail and self._trail[0][0] < t[-1] - self.trail_s:
                self._trail.popleft()
            trail = (t[-1], np.array([p[1] for p in self._trail]), np.array([p[2] for p in self._trail]))
        log_ee(self.rec, run, summary, frame_rate_hz=self.frame_rate_hz, paths="trail", trail=trail)
        if self.model is None and not self.note:
            got = robot_model(run)
            if isinstance(got, str):
                self.note = f"3D view shows the end effector only: {got}"
            else:
                self.model = got[1]
        if self.model is not None:
            frames = deformed_frames(run, exaggeration=self.exaggeration, frame_rate_hz=self.frame_rate_hz,
                                     model=self.model)
            if isinstance(frames, str):
                self.note = f"3D view shows the end effector only: {frames}"
                self.model = None
            else:
                if self.exaggeration is None and frames.max_deflection_m > 0:
                    self.exaggeration = frames.factor      # keep one factor for the whole stream
                log_frames(self.rec, frames, summary)
        self.chunks += 1
        self.samples += summary.n_samples
        self.t_s = float(np.asarray(chunk.t_s)[-1]) if np.size(chunk.t_s) else self.t_s
        if self.chunks == 1 or self.chunks % 10 == 0:
            self._overview()

    def _overview(self) -> None:
        import rerun as rr  # why: rerun (the viewer SDK, ~1 s) loads only when a review runs

        lines = [f"# Live simulation: t = {self.t_s:.2f} s", "",
                 f"- {self.chunks} chunks, {self.samples} samples streamed"]
        if self.exaggeration is not None:
            lines.append(f"- 3D deformation shown x{self.exaggeration:g}")
        if self.note:
            lines.append(f"- note: {self.note}")
        lines.append("- the fatigue panel comes with `flexrobot review RUN.mcap` (or the fatigue node, live)")
        self.rec.log("overview", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)

    def close(self) -> None:
        from . import sinks  # why: sinks loads rerun; this module must stay light

        self._overview()
        sinks.finish(self.rec)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _get(row, key, default=None):
    return row.get(key, default) if isinstance(row, dict) else getattr(row, key, default)


class LiveStudyLogger:
    """Streams a study as it goes: the Pareto scatter grows with every committed configuration,
    lifetimes appear with every fatigue row; close(out_dir) logs the final overview."""

    def __init__(self, target: str = SPAWN, *, m0_kg: float | None = None, name: str = "study", save=None):
        from . import sinks  # why: sinks loads rerun; this module must stay light
        from .blueprint import STUDY_APP, study_blueprint

        self.rec = sinks.new_recording(STUDY_APP, name)
        sinks.attach(self.rec, path=Path(save) if save is not None else None,
                     url=None if target is None else _target_url(target), blueprint=study_blueprint(runs=False))
        self.m0_kg = m0_kg
        self.rows: dict[int, dict] = {}
        self.lifetimes: dict[int, float] = {}

    def configuration(self, row) -> None:
        """A finished configuration: dict or Row with c, status, mass_kg, J_osc_m (J_m_percent optional)."""
        c = int(_get(row, "c"))
        self.rows[c] = {"c": c, "status": str(_get(row, "status", "ok")), "mass_kg": _get(row, "mass_kg"),
                        "J_osc_m": _get(row, "J_osc_m"), "J_m_percent": _get(row, "J_m_percent")}
        self._log()

    def fatigue(self, row) -> None:
        """A finished candidate lifetime: dict with c and lifetime_s (or lifetime_h)."""
        c = int(_get(row, "c"))
        life_s = _get(row, "lifetime_s")
        life_h = _get(row, "lifetime_h")
        if life_s is not None:
            self.lifetimes[c] = float(life_s) / 3600.0
        elif life_h is not None:
            self.lifetimes[c] = float(life_h)
        self._log()

    def _log(self) -> None:
        import rerun as rr  # why: rerun (the viewer SDK, ~1 s) loads only when a review runs

        # why: plot2d loads matplotlib and rerun; this module must stay light
        from .plot2d import Axes2D, padded_range
        from .study_view import COLORS

        ok = [r for r in self.rows.values() if r["status"] == "ok" and r["J_osc_m"] is not None]
        if not ok:
            return
        def jm(r):
            if r["J_m_percent"] is not None:
                return float(r["J_m_percent"])
            return (float(r["mass_kg"]) / self.m0_kg - 1.0) * 100.0 if self.m0_kg else float(r["mass_kg"])
        x = np.array([jm(r) for r in ok])
        y = np.array([float(r["J_osc_m"]) for r in ok]) * 1e3
        front = pareto_mask(np.column_stack([x, y]))
        ax = Axes2D(padded_range(x, pad=0.08), padded_range(y, pad=0.08, include_zero=True))
        ax.log(self.rec, "study/pareto",
               x_label="mass change J_m [%]" if self.m0_kg or ok[0]["J_m_percent"] is not None else "mass [kg]",
               y_label="J_osc = max |EE error| [mm]")
        labels = []
        for r in ok:
            life = self.lifetimes.get(r["c"])
            labels.append(f"{r['c']}" if life is None else
                          f"{r['c']}: {'inf' if math.isinf(life) else f'{life:.3g}'} h")
        self.rec.log("study/pareto/configurations",
                     rr.Points2D(ax.xy(x, y), labels=labels, show_labels=True,
                                 colors=[COLORS["pareto"] if f else COLORS["ok"] for f in front],
                                 radii=rr.Radius.ui_points(np.where(front, 6.0, 3.5))), static=True)
        n_done = len(self.rows)
        self.rec.log("study/summary", rr.TextDocument(
            f"# Study running\n\n{n_done} configurations done, {len(ok)} simulated, {int(front.sum())} on the "
            f"Pareto front so far, {len(self.lifetimes)} lifetimes estimated.", media_type=rr.MediaType.MARKDOWN),
            static=True)

    def close(self, out_dir=None) -> None:
        """Log the final overview from the study directory (when given and complete), then close."""
        from . import sinks  # why: sinks loads rerun; this module must stay light

        if out_dir is not None and (Path(out_dir) / "results.csv").is_file():
            # why: study_view loads matplotlib and rerun; this module must stay light
            from .study_view import log_study, read_study

            log_study(self.rec, read_study(out_dir))
        sinks.finish(self.rec)
