"""The project's numba decorator, used by every compiled kernel, and the first-compile notice.

numba caches a kernel in ``NUMBA_CACHE_DIR``, next to its source (``__pycache__``) or in the
user's cache folder, whichever it can write first; with none writable (a read-only install and
HOME) ``cache=True`` fails at import. :data:`CACHE` is decided once, at import, by asking numba's
own locators for a function of this package: when none is writable the kernels are compiled in
memory in every process, with a one-line notice on stderr.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, TypeVar

from numba import njit

__all__ = ["CACHE", "cache_writable", "kernel", "notify_first_compile"]

F = TypeVar("F", bound=Callable[..., Any])


def _probe() -> None:
    """A function of this package for numba to find a cache location for (never called)."""


def cache_writable(function: Callable[..., Any] = _probe) -> bool:
    """Whether numba finds a writable cache location for ``function``.

    numba raises ``RuntimeError`` (no locator available) when none of its locations is writable.
    """
    try:
        njit(cache=True)(function)
    except RuntimeError:
        return False
    return True


CACHE = cache_writable()
"""Whether the kernels are cached on disk (decided once per process)."""

if not CACHE:
    print(
        "splitcbf-env: no writable numba cache (NUMBA_CACHE_DIR, the package's __pycache__, the "
        "user cache folder): the kernels are compiled again in every process",
        file=sys.stderr,
    )


def kernel(**options: Any) -> Callable[[F], F]:
    """``numba.njit(cache=CACHE, nogil=True, **options)``: the decorator of every kernel."""
    decorate: Callable[[F], F] = njit(cache=CACHE, nogil=True, **options)
    return decorate


def _cached(dispatcher: Any) -> bool:
    """Whether numba's disk cache holds compiled code of ``dispatcher`` for its current source."""
    cache_file = getattr(dispatcher._cache, "_cache_file", None)  # none without a disk cache
    return cache_file is not None and bool(cache_file._load_index())


def notify_first_compile(dispatcher: Any, what: str) -> None:
    """One line on stderr before ``dispatcher``'s first call compiles it (nothing when cached).

    ``what``: what is compiled and about how long it takes. Checked only while the process has
    not compiled or loaded the kernel yet, by reading numba's cache index (cheap).
    """
    if dispatcher.signatures or _cached(dispatcher):
        return
    where = "once per install" if CACHE else "in every process: no writable cache"
    print(f"splitcbf-env: compiling {what} ({where})", file=sys.stderr)
