"""Run a jitted function over arrays of any length in fixed-size batches, so one compile serves all; and the
guards for large batched MJX derivative work on a CPU (sub-batches, one BLAS thread)."""

from __future__ import annotations

import contextlib
import ctypes
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import scipy
from tqdm import tqdm

# Rows per jax.lax.map sub-batch for batched MJX derivatives (the SAE solver, guidance): on a CPU, XLA's batched
# LAPACK kernels under MJX's derivatives can deadlock over a large vmapped batch.
SUB_BATCH = 32


@contextlib.contextmanager
def one_blas_thread():
    """Scipy's bundled OpenBLAS (jaxlib's CPU LAPACK) on one thread for the block, if it is there."""
    libs = sorted((Path(scipy.__file__).parent.parent / "scipy.libs").glob("libscipy_openblas*.so"))
    if not libs:
        yield
        return
    blas = ctypes.CDLL(str(libs[0]))
    threads = blas.scipy_openblas_get_num_threads()
    blas.scipy_openblas_set_num_threads(1)
    try:
        yield
    finally:
        blas.scipy_openblas_set_num_threads(threads)


def in_padded_batches(fn, inputs: tuple[np.ndarray, ...], batch: int, progress: bool = False, desc: str = "batches", dtype=None):
    """fn over the leading axis of inputs, `batch` rows at a time (the last batch padded with its final row).

    fn returns an array or a tuple of arrays; the result is the same, concatenated with the padding dropped.
    """
    n = inputs[0].shape[0]
    parts, as_tuple = [], False
    for start in tqdm(range(0, n, batch), desc=desc, unit="batch", disable=not progress):
        chunk = [a[start:start + batch] for a in inputs]
        k = chunk[0].shape[0]
        chunk = [np.concatenate([c, np.repeat(c[-1:], batch - k, axis=0)]) if k < batch else c for c in chunk]
        out = fn(*(jnp.asarray(c, dtype) for c in chunk))
        as_tuple = isinstance(out, tuple)
        parts.append([np.asarray(o)[:k] for o in (out if as_tuple else (out,))])
    result = tuple(np.concatenate(column) for column in zip(*parts))
    return result if as_tuple else result[0]
