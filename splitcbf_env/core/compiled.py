"""The project's numba decorator, used by every compiled kernel, and the first-compile notice.

numba caches a kernel in ``NUMBA_CACHE_DIR``, next to its source (``__pycache__``) or in the
user's cache folder, whichever it can write first; with none writable (a read-only install and
HOME) ``cache=True`` fails at import. :data:`CACHE` is decided once, at import, by asking numba's
own locators for a function of this package: when none is writable the kernels are compiled in
memory in every process, with a one-line notice on stderr.

numba checks a cached kernel against its own file only, so a kernel whose callee in another
file changed would load stale code (an edited barrier silently ignored). Every cache folder of
this package's kernels therefore carries a stamp, :data:`SOURCES`, the digest of every module in
:data:`KERNEL_FOLDERS`; a folder with another stamp loses its compiled files before any is loaded.
"""

from __future__ import annotations

import hashlib
import os
import sys
from collections.abc import Callable, Hashable, Iterable
from pathlib import Path
from typing import Any, TypeVar

from numba import njit

__all__ = [
    "CACHE",
    "KERNEL_FOLDERS",
    "PACKAGE",
    "SOURCES",
    "Entry",
    "array_types",
    "cache_writable",
    "kernel",
    "notify_first_compile",
    "refresh_cache_folder",
    "sources_digest",
]

F = TypeVar("F", bound=Callable[..., Any])

KERNEL_FOLDERS = ("core", "fused", "fused/models", "safety")
"""The package folders whose modules define kernels (a test checks no other module does)."""

STAMP = "splitcbf-sources"
"""The stamp file's name in a cache folder."""


PACKAGE = Path(__file__).resolve().parents[1]
"""The package folder (``splitcbf_env``)."""


def sources_digest(package: Path = PACKAGE) -> str:
    """The digest of every module in ``package``'s :data:`KERNEL_FOLDERS` (names and bytes)."""
    digest = hashlib.sha256()
    for folder in KERNEL_FOLDERS:
        for path in sorted((package / folder).glob("*.py")):
            digest.update(f"{folder}/{path.name}\0".encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


SOURCES = sources_digest()
"""The kernels' sources as this process imported them."""

_STAMPED: set[str] = set()  # cache folders checked by this process


def refresh_cache_folder(folder: Path, sources: str = SOURCES) -> None:
    """Remove numba's compiled files (``*.nbi``, ``*.nbc``) from ``folder`` unless its stamp is
    ``sources``, then stamp it (written to a temporary name and renamed: never half a stamp).

    Only this package's kernels are cached there: numba keeps one folder per source folder.
    """
    stamp = folder / STAMP
    try:
        if stamp.read_text() == sources:
            return
    except OSError:
        pass
    for path in [*folder.glob("*.nbi"), *folder.glob("*.nbc")]:
        path.unlink(missing_ok=True)
    partial = folder / f"{STAMP}.{os.getpid()}"
    partial.write_text(sources)
    partial.replace(stamp)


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
    """``numba.njit(cache=CACHE, nogil=True, **options)``: the decorator of every kernel.

    With a disk cache, the kernel's cache folder is refreshed (:func:`refresh_cache_folder`)
    the first time this process decorates a kernel there.
    """
    jit = njit(cache=CACHE, nogil=True, **options)

    def decorate(function: F) -> F:
        dispatcher = jit(function)
        cache = getattr(dispatcher, "_cache", None)  # a plain function under NUMBA_DISABLE_JIT=1
        if CACHE and cache is not None:
            folder = cache._cache_path
            if folder not in _STAMPED:
                refresh_cache_folder(Path(folder))
                _STAMPED.add(folder)
        compiled: F = dispatcher
        return compiled

    return decorate


def _cached(dispatcher: Any) -> bool:
    """Whether numba's disk cache holds compiled code of ``dispatcher`` for its current source."""
    cache_file = getattr(dispatcher._cache, "_cache_file", None)  # none without a disk cache
    return cache_file is not None and bool(cache_file._load_index())


def notify_first_compile(dispatcher: Any, what: str) -> None:
    """One line on stderr before ``dispatcher``'s first call compiles it (nothing when cached).

    ``what``: what is compiled and about how long it takes; each ``what`` is said at most once
    per process (a reset's and a step's entries compile the same kernels). Checked only while
    the process has not compiled or loaded the kernel yet, by reading numba's cache index (cheap).
    """
    if what in _NOTIFIED or not hasattr(dispatcher, "signatures") or dispatcher.signatures:
        return  # said already, plain Python (NUMBA_DISABLE_JIT=1) or compiled already
    if _cached(dispatcher):
        return
    _NOTIFIED.add(what)
    where = "once per install" if CACHE else "in every process: no writable cache"
    print(f"splitcbf-env: compiling {what} ({where})", file=sys.stderr)


_NOTIFIED: set[str] = set()  # the notices this process printed


def array_types(arrays: Iterable[Any]) -> tuple[tuple[int, int, bool, bool, bool], ...]:
    """What of each array numba's type depends on: dtype, dimensions, writeable, aligned,
    C-contiguous (a part of an :class:`Entry` key)."""
    return tuple(
        (a.dtype.num, a.ndim, a.flags.writeable, a.flags.aligned, a.flags.c_contiguous)
        for a in arrays
    )


def _one_key(args: tuple[Any, ...]) -> Hashable:
    """Every call has the first call's argument types."""
    return ()


class Entry:
    """A kernel called through its compiled entry points, without numba's per-call typing.

    numba's dispatcher types every argument at every call (about 2 us an array: for the ~100
    arrays of a step's named tuples, more than the kernel itself at small batches). An entry
    point is compiled (or loaded from the cache) for the argument types of the first call with
    each ``key(args)``, then called directly: ``key`` must tell apart every argument type that
    can differ between calls (:func:`array_types` of the arrays a caller supplies). ``what`` is
    the first-compile notice (:func:`notify_first_compile`). Under ``NUMBA_DISABLE_JIT=1`` the
    plain function runs. Pickled without its entry points (found again on the next call).
    """

    def __init__(
        self,
        dispatcher: Any,
        what: str,
        key: Callable[[tuple[Any, ...]], Hashable] = _one_key,
    ) -> None:
        """Wrap a ``kernel``-decorated function."""
        self.dispatcher, self.what, self.key = dispatcher, what, key
        self._points: dict[Hashable, Callable[..., Any]] = {}

    def __getstate__(self) -> dict[str, Any]:
        """Everything but the entry points."""
        return {k: v for k, v in self.__dict__.items() if k != "_points"}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state, _points={})

    def point(self, args: tuple[Any, ...]) -> Callable[..., Any]:
        """The compiled entry point for ``args`` (compiled or loaded on first use of its key)."""
        key = self.key(args)
        point = self._points.get(key)
        if point is None:
            if hasattr(self.dispatcher, "compile"):
                notify_first_compile(self.dispatcher, self.what)
                types = tuple(self.dispatcher.typeof_pyval(a) for a in args)
                point = self.dispatcher.compile(types)
            else:  # plain Python
                point = self.dispatcher
            self._points[key] = point
        return point

    def __call__(self, *args: Any) -> Any:
        """Call the kernel with ``args``."""
        return self.point(args)(*args)
