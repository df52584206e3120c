"""Pareto set of the study criteria (paper eq. (3), Fig. 4): every criterion minimised."""

import numpy as np


def dominates(a, b) -> bool:
    """a dominates b: no worse in every criterion and strictly better in one."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    return bool(np.all(a <= b) and np.any(a < b))


def pareto_mask(F, *, chunk: int = 1024) -> np.ndarray:
    """Boolean mask of the non-dominated rows of F (n points x d criteria, minimised).

    Equal points do not dominate each other, so duplicates on the front are all kept.
    Vectorised pairwise test in row chunks: O(n^2 d) work, O(chunk n d) memory.
    """
    F = np.asarray(F, dtype=float)
    if F.ndim != 2:
        raise ValueError(f"criteria must be a 2-D array (points x criteria), got shape {F.shape}")
    if not np.all(np.isfinite(F)):
        raise ValueError("criteria must be finite")
    n = F.shape[0]
    mask = np.ones(n, dtype=bool)
    for start in range(0, n, chunk):
        block = F[start:start + chunk]                    # (b, d): is row i dominated by any j?
        le = np.all(F[None, :, :] <= block[:, None, :], axis=2)
        lt = np.any(F[None, :, :] < block[:, None, :], axis=2)
        mask[start:start + chunk] = ~np.any(le & lt, axis=1)
    return mask


def pareto_order(F) -> np.ndarray:
    """Indices of the non-dominated rows sorted by the first criterion (then the second)."""
    F = np.asarray(F, dtype=float)
    idx = np.flatnonzero(pareto_mask(F))
    return idx[np.lexsort(F[idx].T[::-1])]
