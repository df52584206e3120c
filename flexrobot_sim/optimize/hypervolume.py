"""Hypervolume indicator of a set of minimised objective vectors (Zitzler & Thiele 1998).

optuna 5.1 keeps its hypervolume in the private ``optuna._hypervolume`` and pymoo is not a
dependency, so the exact value is computed here: in 2-D the sum of the rectangles between the
sorted front and the reference point, in 3-D by slicing along the third objective (the "HSO"
slicing of While et al. 2006: the volume is the sum of slab heights times the 2-D hypervolume
of the points below each slab).
"""

import numpy as np

from flexrobot_sim.study.pareto import pareto_mask

REFERENCE = 1.1     # reference point in every normalised objective (ideal 0, nadir 1)


def _hv2(P: np.ndarray, ref: np.ndarray) -> float:
    """2-D: with the front sorted by f1 (so f2 falls), the rectangles (x_{i+1} - x_i)(r2 - y_i)."""
    if len(P) == 0:
        return 0.0
    F = P[pareto_mask(P)]
    F = F[np.lexsort((F[:, 1], F[:, 0]))]
    x_next = np.append(F[1:, 0], ref[0])
    return float(np.sum((x_next - F[:, 0]) * (ref[1] - F[:, 1])))


def hypervolume(points, reference) -> float:
    """Volume dominated by the points and bounded by the reference point (2 or 3 objectives).

    Points not strictly better than the reference in every objective add nothing.
    """
    P = np.asarray(points, dtype=float).reshape(-1, len(reference))
    ref = np.asarray(reference, dtype=float)
    if not np.all(np.isfinite(P)) or not np.all(np.isfinite(ref)):
        raise ValueError("hypervolume needs finite points and a finite reference point")
    P = P[np.all(P < ref, axis=1)]
    if ref.size == 2:
        return _hv2(P, ref)
    if ref.size != 3:
        raise ValueError(f"hypervolume of {ref.size} objectives is not implemented (2 or 3)")
    if len(P) == 0:
        return 0.0
    P = P[pareto_mask(P)]
    z = np.unique(P[:, 2])
    heights = np.diff(np.append(z, ref[2]))
    return float(sum(h * _hv2(P[P[:, 2] <= zi, :2], ref[:2]) for zi, h in zip(z, heights, strict=True)))


def normalise(sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Ideal and nadir point of the union of the sets' Pareto fronts (a flat objective: range 1)."""
    fronts = [F[pareto_mask(F)] for F in (np.asarray(S, float) for S in sets) if len(F)]
    if not fronts:
        raise ValueError("no points to normalise")
    U = np.vstack(fronts)
    ideal, nadir = U.min(axis=0), U.max(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, 1.0)
    return ideal, span


def normalised_hypervolume(sets: list[np.ndarray], ideal=None, span=None) -> list[float]:
    """Hypervolume of each set with the objectives scaled to (f - ideal) / span, ideal and span
    from the union of the sets' fronts unless given, and the reference point REFERENCE in each
    (the same reference for every set, so the values compare)."""
    if ideal is None or span is None:
        ideal, span = normalise(sets)
    d = len(ideal)
    return [hypervolume((np.asarray(S, float).reshape(-1, d) - ideal) / span, np.full(d, REFERENCE))
            for S in sets]


def history(F: np.ndarray, ideal=None, span=None) -> np.ndarray:
    """Normalised hypervolume of the first k points for k = 1..n (of the final normalisation)."""
    F = np.asarray(F, float)
    if len(F) == 0:
        return np.zeros(0)
    if ideal is None or span is None:
        ideal, span = normalise([F])
    return np.array([normalised_hypervolume([F[:k]], ideal, span)[0] for k in range(1, len(F) + 1)])


def compare_fronts(F_search: np.ndarray, F_grid: np.ndarray) -> dict:
    """The search's and the grid's hypervolume of (J_m, J_osc) under one normalisation (ideal and
    nadir of both fronts, reference REFERENCE), and the search's front points no grid point
    dominates."""
    F_search, F_grid = np.asarray(F_search, float).reshape(-1, 2), np.asarray(F_grid, float).reshape(-1, 2)
    hv_search, hv_grid = normalised_hypervolume([F_search, F_grid])
    front = F_search[pareto_mask(F_search)] if len(F_search) else F_search
    free = [p for p in front if not np.any(np.all(F_grid <= p, axis=1) & np.any(F_grid < p, axis=1))]
    return dict(hv_search=hv_search, hv_grid=hv_grid, ratio=hv_search / hv_grid if hv_grid > 0 else float("nan"),
                undominated=np.array(free).reshape(-1, 2))
