"""Ray for the project's commands: start or join it, and run independent jobs as Ray tasks.

:func:`ray_session` connects to a running cluster (``address``) or starts a local Ray with the
machine's cores, unless Ray is already initialised (a test's or a user's own ``ray.init``), and
shuts down only what it started. :func:`run_jobs` calls ``fn(job)`` for every job, in this
process with ``workers=1`` or as Ray tasks otherwise, and hands each result over as it arrives;
a task whose worker dies (killed, out of memory) is retried up to :data:`MAX_RETRIES` times, and
since every job is a pure function of its arguments the retried result is the same.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from typing import Any, TypeVar

__all__ = ["MAX_RETRIES", "ray_session", "run_jobs"]

MAX_RETRIES = 3
"""Retries of a Ray task whose worker died."""

J = TypeVar("J")
R = TypeVar("R")


@contextlib.contextmanager
def ray_session(address: str | None = None) -> Iterator[None]:
    """Ray connected for the duration: ``address`` or a local Ray with ``os.cpu_count()`` CPUs."""
    import ray

    if ray.is_initialized():
        yield
        return
    if address:
        ray.init(address=address, logging_level=logging.WARNING)
    else:
        ray.init(num_cpus=os.cpu_count(), include_dashboard=False, logging_level=logging.WARNING)
    try:
        yield
    finally:
        ray.shutdown()


def run_jobs(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    workers: int = 1,
    address: str | None = None,
    on_result: Callable[[int, R], None] | None = None,
) -> list[R]:
    """``[fn(job) for job in jobs]``, as Ray tasks (at most ``workers`` at a time) if workers > 1.

    ``on_result(index, result)`` is called as each result arrives (in completion order); the
    returned list is in the order of ``jobs``.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    results: dict[int, R] = {}

    def done(index: int, result: R) -> None:
        results[index] = result
        if on_result is not None:
            on_result(index, result)

    if workers == 1 and address is None:
        for index, job in enumerate(jobs):
            done(index, fn(job))
        return [results[i] for i in range(len(jobs))]
    import ray

    with ray_session(address):
        task = ray.remote(max_retries=MAX_RETRIES, retry_exceptions=False, num_cpus=1)(fn)
        pending: dict[Any, int] = {}
        queue = deque(enumerate(jobs))
        while queue or pending:
            while queue and len(pending) < workers:
                index, job = queue.popleft()
                pending[task.remote(job)] = index
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                done(pending.pop(ref), ray.get(ref))
    return [results[i] for i in range(len(jobs))]
