"""
numpy's kernels without their Python wrappers: the same answers, bitwise, for tiny arrays.

A laser frame makes tens of thousands of numpy calls on arrays of 2-200 elements (a track's
points, 2x2 and 3x3 matrices), where a call's Python-level argument handling costs more than
its arithmetic. These call the C kernels those functions end in, with the arguments the
perception passes (measured, ``python -m ellipsoid_tools.perception_profile``: ``eigh`` on a
3x3 ~20 us -> ~4 us; ``einsum`` saves its dispatch). Each is pinned to its numpy function by
``test/test_numpy_direct.py``.
"""
from __future__ import annotations

import math

import numpy as np

try:        # numpy >= 1.26.1 (numpy._core; requirements.txt pins 2); older: the public functions
    from numpy._core._multiarray_umath import c_einsum
    from numpy.linalg._umath_linalg import eigh_lo as _EIGH_LOWER   # np.linalg.eigh's UPLO='L'
except ImportError:  # pragma: no cover - numpy < 1.26.1 (no numpy._core)
    c_einsum = np.einsum
    _EIGH_LOWER = None


def einsum(subscripts: str, *operands: np.ndarray, out: np.ndarray | None = None
           ) -> np.ndarray:
    """Return numpy's einsum of ``operands`` (``optimize=False``, its default), into ``out``."""
    if out is None:
        return c_einsum(subscripts, *operands)
    return c_einsum(subscripts, *operands, out=out)


def symmetric_eigh(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return ``np.linalg.eigh(matrix)`` for a real symmetric float64 matrix (or a stack).

    The same LAPACK call (numpy's ``eigh_lo`` gufunc) without ``eigh``'s argument checks and
    error-state context. A result with a non-finite eigenvalue (a non-finite matrix, or no
    convergence: the gufunc fills NaN) is asked of ``np.linalg.eigh`` again, so whatever it
    does then (NaN, or its ``LinAlgError``) is what happens.
    """
    if _EIGH_LOWER is None:  # pragma: no cover - numpy < 1.26.1
        return np.linalg.eigh(matrix)
    values, vectors = _EIGH_LOWER(matrix, signature='d->dd')
    if not math.isfinite(float(np.add.reduce(values, axis=None))):   # any NaN or inf in it
        return np.linalg.eigh(matrix)
    return values, vectors
