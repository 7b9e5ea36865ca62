"""numpy's LAPACK kernels for the tiny (3x3) systems of the simulation loops, called without the wrappers'
per-call checks and errstate (~15 us each, more than the solve itself). Same kernels, so the same bits as
np.linalg.inv / solve / svd / det."""

from __future__ import annotations

import numpy as np

try:
    from numpy.linalg import _umath_linalg

    def inv(a: np.ndarray) -> np.ndarray:
        """np.linalg.inv of a non-singular float64 matrix."""
        return _umath_linalg.inv(a, signature="d->d")

    def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """np.linalg.solve(a, b) of a non-singular float64 matrix `a` and a vector `b`."""
        return _umath_linalg.solve1(a, b, signature="dd->d")

    def svd(a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """np.linalg.svd(a) (full matrices) of a finite float64 matrix; NaNs where LAPACK fails to converge
        (np.linalg.svd raises)."""
        return _umath_linalg.svd_f(a, signature="d->ddd")

    def det(a: np.ndarray) -> float:
        """np.linalg.det of a float64 matrix."""
        return _umath_linalg.det(a, signature="d->d")

except ImportError:  # pragma: no cover - numpy's private module moved
    inv = np.linalg.inv
    solve = np.linalg.solve
    svd = np.linalg.svd
    det = np.linalg.det


def clip(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """np.clip(x, lo, hi) for arrays (the same values, without its dispatch)."""
    return np.minimum(np.maximum(x, lo), hi)
