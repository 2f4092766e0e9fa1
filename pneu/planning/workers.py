"""Worker threads for the planner's independent pieces of work.

A layer's Warnsdorff walks under the 24 direction priorities (runs.plan_layer) are independent of each
other: each is a pure function of the layer and its start. Their kernels (walk._walk, polish._polish)
release the GIL (compiled ``nogil``), so on a machine with two or more usable cores they run side by side
in threads. The caller still consumes the results one by one in priority order and applies its own
sequential accept/stop rule, so the chosen order is the one a single thread finds; a consumer that stops
early only wastes the few results computed ahead of it (at most the number of workers).

On a single usable core (os.sched_getaffinity: a pinned or containerised process) there are no threads
at all and every result is computed when it is asked for, exactly as a plain loop would.
"""

from __future__ import annotations

import os
from collections import deque
from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")
R = TypeVar("R")

# More workers only compute further ahead of a consumer that may stop: two already keep both cores of the
# machines this runs on busy, four bound the waste on bigger ones.
MAX_WORKERS = 4


def usable_cpus() -> int:
    """Cores this process may run on (its affinity mask, not the machine's count)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        return os.cpu_count() or 1


class Workers:
    """A small thread pool whose ``ordered`` yields results in input order; without threads when ``n`` is 1.
    Use as a context manager: leaving it waits for the tasks still running (each is finite) and drops the
    queued ones, also when the consumer raised."""

    def __init__(self, n: int | None = None):
        self.n = max(1, min(usable_cpus(), MAX_WORKERS) if n is None else int(n))
        self._pool = None
        if self.n > 1:
            from concurrent.futures import ThreadPoolExecutor  # imported only where threads are used
            self._pool = ThreadPoolExecutor(self.n, thread_name_prefix="pneu-plan")

    def ordered(self, fn: Callable[[T], R], items: Iterable[T]) -> Iterator[R]:
        """fn(item) for each item, in order, computed up to ``n`` items ahead of the consumer. An exception
        from fn is raised here, at that item, as the plain loop would raise it."""
        if self._pool is None:
            for item in items:
                yield fn(item)
            return
        it = iter(items)
        ahead: deque = deque()
        try:
            for item in it:
                ahead.append(self._pool.submit(fn, item))
                if len(ahead) >= self.n:
                    break
            while ahead:
                result = ahead.popleft().result()
                for item in it:  # keep n in flight
                    ahead.append(self._pool.submit(fn, item))
                    break
                yield result
        finally:
            for f in ahead:  # the consumer stopped (or raised): what has not started never will
                f.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "Workers":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
