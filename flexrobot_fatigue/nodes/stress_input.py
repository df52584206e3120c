"""The stress input of the analysing nodes (fatigue node, lifetime monitor): raw STRESS messages
decoded (decode_stress), checked (StressChecker) before they may touch any damage state, and
held back until the run description names the materials (StressInput). ROS-free: the nodes
hand in the raw bytes."""

import time

import numpy as np

from flexrobot_common import cdr, topics
from flexrobot_common.errors import UserError
from flexrobot_common.run_info import parse_run_info


class StressBatch:
    """One accepted stress message: points in the accumulator order, t (n,), sigma/tau (n, p)."""
    __slots__ = ("points", "t_ns", "sigma_pa", "tau_pa")

    def __init__(self, points, t_ns, sigma_pa, tau_pa):
        self.points, self.t_ns, self.sigma_pa, self.tau_pa = points, t_ns, sigma_pa, tau_pa

    @property
    def t_s(self) -> np.ndarray:
        return self.t_ns / 1e9


def decode_stress(data) -> cdr.Trajectory:
    """A raw STRESS message, decoded; ValueError('undecodable stress message: ...') if it is not."""
    try:
        return cdr.decode_trajectory(data)
    except ValueError as exc:                      # (UnicodeDecodeError included)
        raise ValueError(f"undecodable stress message: {exc}") from None


class StressChecker:
    """Validates decoded STRESS messages (topics.py layout, decode_stress) before they may touch
    any damage state.

    Rejects, with a reason: channel names that are not <point>.sigma/<point>.tau pairs, points
    other than the known ones, a run id (header.frame_id, when not empty) other than the
    current run's, a value count per sample other than the channel count, non-finite values,
    times not increasing (within the message and after the run's last sample). set_points (from
    the run info) fixes the point list; with adopt_points the first accepted message may fix it
    instead, without, a message before set_points is rejected (the lifetime monitor: one stray
    message must not decide which points a service life has). Later messages may order the
    channels differently.
    """

    def __init__(self, points=None, *, adopt_points: bool = True):
        self.points: list[str] | None = list(points) if points else None
        self.adopt_points = adopt_points
        # names of accepted messages -> their sigma and tau columns in self.points order: a
        # stream repeats its names, so their checks run once
        self._columns: dict[tuple[str, ...], tuple[list[int], list[int]]] = {}

    def set_points(self, points) -> None:
        self.points = list(points) if points else None
        self._columns.clear()

    def check(self, msg: cdr.Trajectory, last_t_ns: int | None = None, run_id: str | None = None) -> StressBatch:
        """StressBatch of a decoded message or ValueError naming what is wrong (in the order
        the checks are listed above, names first). run_id: the current run's id (None: any)."""
        names = msg.joint_names
        key = tuple(names)
        columns = self._columns.get(key)
        if columns is None:
            points, s_idx, t_idx = topics.split_stress_channels(names)   # ValueError: unknown channel
            if len(set(names)) != len(names):
                raise ValueError("stress message repeats a channel name")
            if self.points is None and not self.adopt_points:
                raise ValueError(f"stress message before any run info: its points {points} are not known "
                                 f"stress points of this service life")
        if msg.frame_id and run_id is not None and msg.frame_id != run_id:
            raise ValueError(f"stress message of run {msg.frame_id!r}, not of the current run {run_id or '(no id)'!r}")
        n = msg.offsets_ns.size
        if n == 0:
            raise ValueError("stress message without samples")
        if msg.positions.shape != (n, len(names)):
            raise ValueError(f"stress samples carry {msg.positions.shape[1]} values for {len(names)} channels")
        if not np.isfinite(msg.positions).all():
            bad = np.argwhere(~np.isfinite(msg.positions))[0]
            raise ValueError(f"non-finite stress {msg.positions[bad[0], bad[1]]} in channel {names[bad[1]]!r} "
                             f"at sample {bad[0]}")
        t_ns = msg.t_ns
        if n > 1 and (t_ns[1:] <= t_ns[:-1]).any():
            raise ValueError("stress sample times are not increasing within the message")
        if last_t_ns is not None and t_ns[0] <= last_t_ns:
            raise ValueError(f"stress message starts at t = {t_ns[0] / 1e9!r} s, not after the last sample "
                             f"(t = {last_t_ns / 1e9!r} s)")
        if columns is None:
            columns = self._known_columns(points, s_idx, t_idx)
            if len(self._columns) >= 64:               # (bounded, whatever the publishers send)
                self._columns.clear()
            self._columns[key] = columns
        s_cols, t_cols = columns
        return StressBatch(self.points, t_ns, msg.positions.take(s_cols, axis=1), msg.positions.take(t_cols, axis=1))

    def _known_columns(self, points, s_idx, t_idx) -> tuple[list[int], list[int]]:
        """The sigma and tau columns in self.points order (the first message fixes it);
        ValueError when the message's points are others."""
        if self.points is None:
            self.points = points
        elif set(points) != set(self.points):
            extra = sorted(set(points) - set(self.points))
            missing = sorted(set(self.points) - set(points))
            raise ValueError(f"stress channels do not match the known points (unknown: {extra}, missing: {missing})")
        order = [points.index(p) for p in self.points]
        return [s_idx[i] for i in order], [t_idx[i] for i in order]


class StressInput:
    """The stress input of the analysing nodes (fatigue node, lifetime monitor): raw STRESS
    messages that arrive before core.ready (no run info yet) wait, up to run_info_timeout_s
    (then the default material is used); the others go to core.feed_message, whose
    ValueError/UserError rejects a message (counted in core.rejected, logged, damage untouched);
    fed() runs after each accepted one. After `closing` is set, arriving messages are ignored.

    The run protocol (README, topic contract): a run starts only with a RUN_INFO message
    (take_run_info calls core.start_run), never because a stamp went back; the core's
    feed_message rejects messages of another run id and stamps not after the run's last sample.
    The core has: ready, accs, run_id (None = no run announced), point_materials, rejected,
    start_run(run_id, points), feed_message(data)."""

    def __init__(self, core, log, work, run_info_timeout_s: float, fed):
        self.core, self.log, self.work, self.fed = core, log, work, fed
        self.run_info_timeout_s = float(run_info_timeout_s)
        self.waiting: list = []                     # raw stress messages before the materials are known
        self.waiting_since = None
        self.closing = False
        self.received = 0                           # stress messages that arrived
        self.run_infos = 0                          # run descriptions that arrived

    def on_stress(self, data) -> None:
        if self.closing:
            return
        self.work.tick()
        self.received += 1
        if not self.core.ready:
            self.waiting.append(data)
            self.waiting_since = self.waiting_since or time.monotonic()
            return
        self.feed(data)

    def feed(self, data) -> None:
        try:
            self.core.feed_message(data)
        except (ValueError, UserError) as exc:
            self.core.rejected += 1
            self.log.warning(f"rejected stress message ({exc}); damage unchanged")
            return
        self.fed()

    def flush(self) -> None:
        """Feed the waiting messages (call once the materials are known)."""
        waiting, self.waiting, self.waiting_since = self.waiting, [], None
        for data in waiting:
            self.feed(data)

    def take_run_info(self, msg) -> dict | None:
        """A RUN_INFO message: a start description (final false) always starts a new run, even
        with the current id (a file replayed twice is two runs); an end description (final
        true) closes the current run when its id is the current one (or the current run has
        none yet: it gets this id), else it starts a run too. The parsed info with
        info["new_run"], or None (after a warning) when it is not a run description. The caller
        then flush()es."""
        self.work.tick()
        try:
            info = parse_run_info(msg.data)
        except ValueError as exc:
            self.log.warning(f"ignoring run info: {exc}")
            return None
        self.run_infos += 1
        run_id, core = info["run_id"], self.core
        current = core.run_id
        new = not info.get("final") or (current is None and not core.accs) or (current is not None and run_id != current)
        before = core.point_materials
        if new or before is None:
            core.point_materials = {str(k): str(v) for k, v in info[topics.META_POINTS].items()}
        if new:
            points = info.get("stress_points") or list(info[topics.META_POINTS])
            try:
                core.start_run(run_id, points)
            except UserError as exc:                 # (e.g. a material this node does not know)
                core.point_materials = before
                self.log.warning(f"ignoring run info: {exc}")
                return None
            self.log.info(f"run {run_id or '(no id)'} started: {len(points)} stress points")
        elif current is None:
            core.run_id = run_id
        info["new_run"] = new
        return info

    def check_timeout(self) -> None:
        """From the periodic job: no run info after run_info_timeout_s: use the default material."""
        if self.waiting and time.monotonic() - self.waiting_since > self.run_info_timeout_s:
            self.log.warning(f"no run info after {self.run_info_timeout_s:g} s: using the default material")
            self.core.point_materials = {}
            self.flush()
