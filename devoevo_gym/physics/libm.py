"""Elementary functions of arrays by the C library, as the compiled kernels call it.

numpy dispatches its own ``sin``, ``cos``, ``exp``, ``log`` and ``arctan2`` on the CPU: on
AVX-512 machines it takes code of its own (its ``X86_V4`` target, see
``numpy._core._multiarray_umath.__cpu_targets_info__``), which differs from libm's in the last
bits (the voxel robot's turns did, between an AVX-512 and an AVX2 machine).  Whatever feeds a
simulation or a record (a body's geometry, its gait's phases, drag, selection) takes these
instead, as the compiled kernels call libm, so that a run resumed on another machine writes the
records it would have written, as far as the C library gives the same bits there (glibc picks
its own variants by CPU too: x86-64 machines with FMA take the same ones).  Elsewhere numpy's
agree with libm's (on an AVX2 machine, for 2 M random arguments each), so nothing made there
changes.  For finite arguments inside each function's domain (``math`` raises outside it).
"""

from __future__ import annotations

import math

import numpy as np


def _each(fn, *arrays) -> np.ndarray:
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    values = [fn(*v) for v in zip(*(a.ravel().tolist() for a in arrays))]
    return np.array(values, dtype=np.float64).reshape(arrays[0].shape)


def sin(x) -> np.ndarray:
    return _each(math.sin, x)


def cos(x) -> np.ndarray:
    return _each(math.cos, x)


def exp(x) -> np.ndarray:
    return _each(math.exp, x)


def log(x) -> np.ndarray:
    return _each(math.log, x)


def atan2(y, x) -> np.ndarray:
    return _each(math.atan2, y, x)
