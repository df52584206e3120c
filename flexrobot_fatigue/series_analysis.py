"""Algorithm 2 on every point of a stress series, as a whole history or as a periodic steady state.

- history: every sample counted once, the rainflow residue as half cycles (ASTM E1049-85);
  t_life = t_task / D (eq. 5) with t_task the series' span. What a service history is.
- periodic: the last complete task cycle repeated forever (periodic.analyse_period), t_life =
  t_cycle / D_cycle. What the load case of a design is, and the same whether 1 or 10 cycles
  follow the warm-up. A series without task-cycle marks is taken as exactly one period.

The start transient has died away when the damage per cycle of the critical point changes by at
most TRANSIENT_TOL between the last two complete cycles (transient_change); with one cycle only it
cannot be checked. Every point is also checked statically (static_strength): max von Mises above
R_m means lifetime 0.
"""

import dataclasses
import math
from dataclasses import dataclass

from flexrobot_common.errors import UserError

from .accumulator import analyse_point
from .lifetime import PointLifetime
from .periodic import analyse_period, cycle_windows, period_of_table
from .static_strength import FAILS, StaticStrength, static_strength

TRANSIENT_TOL = 0.01


@dataclass
class PointResult:
    point: str
    material: str
    result: PointLifetime
    static: StaticStrength


@dataclass
class SeriesAnalysis:
    periodic: bool
    t_cycle_s: float | None            # the analysed period (periodic), else None
    task_cycles: int                   # complete task cycles marked in the series (0: none marked)
    transient_change: float | None     # |D_last - D_prev| / max of both at the critical point; None: < 2 cycles
    points: list[PointResult]

    def warnings(self) -> list[str]:
        """Lines for the user about the steady state and static strength."""
        out = []
        if self.periodic and self.task_cycles == 1:
            out.append("the run has one task cycle, which starts from rest: its damage per cycle is not the "
                       "steady state (simulate 3 or more cycles: the first is the start transient)")
        if self.transient_change is not None and self.transient_change > TRANSIENT_TOL:
            out.append(f"the damage per cycle changes by {self.transient_change * 100:.3g} % between the last two "
                       f"task cycles: the start transient has not died away (simulate more cycles)")
        out += [p.static.describe(p.point) for p in self.points if p.static.verdict != "ok"]
        return out


def _critical_damage(results) -> tuple[int, float]:
    i = max(range(len(results)), key=lambda j: results[j].damage)
    return i, results[i].damage


def analyse(series, materials: dict, *, periodic: bool, angles_deg=None, haigh="fkm",
            miner="original") -> SeriesAnalysis:
    """Analyse every point of a replay.StressSeries; materials: point -> Material."""
    t = series.t_s
    ends = getattr(series, "cycle_end_s", None)
    windows = cycle_windows(t, ends) if ends is not None else []
    if periodic and ends is not None and not windows:
        raise UserError(f"{series.source or 'the series'}: no complete task cycle within its samples")
    kw = dict(angles_deg=angles_deg, haigh=haigh, miner=miner)

    def period_of_point(j, idx, t_cycle_s):
        p = series.point_names[j]
        return analyse_period(series.sigma_pa[idx, j], series.tau_pa[idx, j], materials[p], t_cycle_s=t_cycle_s,
                              name=p, **kw)

    def period(idx, t_cycle_s):
        return [period_of_point(j, idx, t_cycle_s) for j in range(len(series.point_names))]

    change = None
    if not periodic:
        t_cycle = None
        results = [analyse_point(t, series.sigma_pa[:, j], series.tau_pa[:, j], materials[p], name=p, **kw)
                   for j, p in enumerate(series.point_names)]
    elif windows:
        idx, t_cycle = windows[-1]
        results = period(idx, t_cycle)
        if len(windows) >= 2:
            i, d_last = _critical_damage(results)
            d_prev = period_of_point(i, *windows[-2]).damage    # the criterion needs the critical point only
            top = max(d_last, d_prev)
            change = abs(d_last - d_prev) / top if top > 0 else 0.0
    else:
        t_cycle = period_of_table(t)
        results = period(slice(None), t_cycle)
    points = []
    for j, (p, r) in enumerate(zip(series.point_names, results, strict=True)):
        st = static_strength(t, series.sigma_pa[:, j], series.tau_pa[:, j], materials[p])
        if st.verdict == FAILS:
            r = dataclasses.replace(r, lifetime_s=0.0)     # it breaks at the first load
        elif not math.isfinite(r.damage):
            raise UserError(f"point {p!r}: the mean stress on the {r.critical_angle_deg:g} deg plane reaches R_m, "
                            f"so the {haigh} Haigh diagram allows no amplitude (static failure)")
        points.append(PointResult(p, materials[p].name, r, st))
    return SeriesAnalysis(periodic=periodic, t_cycle_s=t_cycle, task_cycles=len(windows), transient_change=change,
                          points=points)
