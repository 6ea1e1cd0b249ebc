"""The splitting kernels of one copy (``fused/advance.py``) called on plain arrays."""

import numpy as np

from splitcbf_env.fused.advance import _links, _project_simplex, _split_global, _split_local


def _flags(m, n, failed, satisfied, missed):
    return (
        np.zeros(n, bool) if failed is None else np.asarray(failed, bool),
        np.zeros(m, bool) if satisfied is None else np.asarray(satisfied, bool),
        np.zeros(m, bool) if missed is None else np.asarray(missed, bool),
    )


def split_global(alpha, h, *, beta, dt, floor, failed=None, satisfied=None, missed=None, py=False):
    """One step of eq. 9-10 (``_split_global``) on ``(M, N)`` shares and barrier values."""
    alpha, h = np.array(alpha, float), np.array(h, float)
    m, n = h.shape
    out, held = np.empty((m, n)), np.empty((m, n))
    run = _split_global.py_func if py else _split_global
    run(
        alpha,
        np.zeros((m, n)),
        h,
        *_flags(m, n, failed, satisfied, missed),
        beta,
        dt,
        floor,
        out,
        held,
    )
    return out


def split_local(
    alpha,
    held,
    h,
    x,
    *,
    comm_range,
    beta,
    dt,
    floor,
    dropout=0.0,
    seed=0,
    k=0,
    failed=None,
    satisfied=None,
    missed=None,
):
    """One step of the local protocol (``_split_local``) over the links of centres ``x``."""
    alpha, held, h = np.array(alpha, float), np.array(held, float), np.array(h, float)
    m, n = h.shape
    out, held_new = np.empty((m, n)), np.empty((m, n))
    _split_local(
        alpha,
        held,
        h,
        *_flags(m, n, failed, satisfied, missed),
        np.asarray(x, float),
        seed,
        k,
        comm_range,
        dropout,
        beta,
        dt,
        floor,
        out,
        held_new,
    )
    return out, held_new


def link_matrix(x, *, comm_range=np.inf, dropout=0.0, seed=0, k=0):
    """``_links`` as a dense ``(N, N)`` matrix: entry (i, j) when robot i hears robot j."""
    x = np.asarray(x, float)
    start, nbr = _links(x, seed, k, comm_range, dropout)
    n = x.shape[0]
    a = np.zeros((n, n), bool)
    for i in range(n):
        heard = nbr[start[i] : start[i + 1]]
        assert np.all(np.diff(heard) > 0)  # ascending, no repeats
        a[i, heard] = True
    return a


def project(v, mask, lower):
    """``_project_simplex`` of one row."""
    v, lower = np.asarray(v, float), np.asarray(lower, float)
    n = v.shape[0]
    out = np.empty(n)
    _project_simplex(v, np.asarray(mask, bool), lower, np.empty(n), np.empty(n), out)
    return out
