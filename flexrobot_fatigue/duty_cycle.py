"""Lifetime under a duty cycle of several load cases (Palmgren-Miner over the operating time).

A robot spends the share s_i of its operating time on load case i (sum s_i = 1).  Case i alone gives
at point p the damage D_i,p over its duration t_i (a task, or one period of its steady state), i.e.
the damage rate D_i,p / t_i = 1 / L_i,p with L_i,p its single-case lifetime (lifetime.py, eq. 5).
Miner's linear accumulation over the mixed operation gives the damage rate and the lifetime

    d_p = sum_i s_i D_i,p / t_i,        L_p = 1 / d_p,        L = min_p L_p = 1 / max_p d_p .

Evaluated as L_p = L_r,p / (s_r + sum_{i != r} s_i L_r,p / L_i,p), r the case of the largest damage
rate s_i / L_i,p at p: the same number, and a mix of one case with share 1 is that case's lifetime
bit for bit.  Cases without damage (L = inf) add nothing; no damage anywhere gives L = inf.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flexrobot_common.errors import UserError

SHARE_SUM_TOL = 1e-9


@dataclass(frozen=True)
class CaseShare:
    """One load case of a duty cycle: its name and its share of the operating time."""

    name: str
    share: float


def check_shares(cases: list[CaseShare], where: str = "load cases") -> None:
    """UserError unless every share is in [0, 1], names are unique and the shares sum to 1 (+-1e-9)."""
    if not cases:
        raise UserError(f"{where}: no load case given")
    names = [c.name for c in cases]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise UserError(f"{where}: load case {dup!r} appears twice")
    for c in cases:
        if isinstance(c.share, bool) or not isinstance(c.share, int | float) or not 0.0 <= c.share <= 1.0:
            raise UserError(f"{where}: share of {c.name!r} = {c.share!r} must be a number in [0, 1]")
    total = math.fsum(c.share for c in cases)
    if abs(total - 1.0) > SHARE_SUM_TOL:
        raise UserError(f"{where}: the shares sum to {total:.12g}, not 1 (each share is the case's fraction of "
                        f"the operating time: {', '.join(f'{c.name} {c.share:g}' for c in cases)})")


def mixed_lifetime(shares, lifetimes_s) -> float:
    """L = 1 / sum_i s_i / L_i (module doc) for one point: shares (k,), single-case lifetimes (k,) in s."""
    rates = [s / L if L > 0 else (math.inf if s > 0 else 0.0) for s, L in zip(shares, lifetimes_s, strict=True)]
    if not any(r > 0 for r in rates):
        return math.inf
    r = max(range(len(rates)), key=lambda i: rates[i])
    L_r = lifetimes_s[r]
    if L_r <= 0:
        return 0.0
    rest = math.fsum(s * (L_r / L) for i, (s, L) in enumerate(zip(shares, lifetimes_s, strict=True))
                     if i != r and s > 0 and L < math.inf)
    return L_r / (shares[r] + rest)


def damage_rate_per_s(shares, lifetimes_s) -> float:
    """d = sum_i s_i / L_i (1/s): the damage the mixed operation does per second at one point."""
    return math.fsum(s / L if L > 0 else (math.inf if s > 0 else 0.0) for s, L in zip(shares, lifetimes_s,
                                                                                      strict=True))


def parse_case_argument(text: str) -> tuple[str, float]:
    """'FILE:SHARE' (SHARE a number in [0, 1]) -> (FILE, share); the last colon splits."""
    path, sep, raw = text.rpartition(":")
    if not sep or not path:
        raise UserError(f"--case {text!r} must be FILE:SHARE (e.g. run_a.mcap:0.7)")
    try:
        share = float(raw)
    except ValueError:
        raise UserError(f"--case {text!r}: share {raw!r} is not a number") from None
    if not 0.0 <= share <= 1.0:
        raise UserError(f"--case {text!r}: share {share:g} must be in [0, 1]")
    return path, share


__all__ = ["CaseShare", "check_shares", "damage_rate_per_s", "mixed_lifetime", "parse_case_argument"]
