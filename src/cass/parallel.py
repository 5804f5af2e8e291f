"""Run a job's tasks in spawned worker processes, and stop with one clear line if they die.

cass starts its workers with ``spawn`` (EGL contexts and torch threads do not survive
``fork``). A spawned worker re-imports the script that started the job; a script that calls
a cass job with ``workers > 1`` at its top level, without ``if __name__ == "__main__":``,
makes every worker start the job again. ``multiprocessing.Pool`` then replaces the dead
workers for ever; here the job stops with :class:`WorkerError` instead.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from cass.errors import WorkerError

__all__ = ["spawn_map"]

_WHY = (
    "worker processes stopped before finishing their tasks. Workers are started with "
    "'spawn', which re-imports the calling script: run a job with workers > 1 from a "
    'script only under `if __name__ == "__main__":`, or use workers=1'
)


def _inside_worker_bootstrap() -> bool:
    # multiprocessing sets this private flag while a spawned child imports the parent's
    # main module; it is what its own "bootstrapping phase" check reads
    return bool(getattr(mp.current_process(), "_inheriting", False))


def spawn_map(
    fn: Callable,
    tasks: Iterable,
    workers: int,
    *,
    ordered: bool = True,
    initializer: Callable[[], None] | None = None,
) -> Iterator:
    """Yield ``fn(task)`` for every task, computed in ``workers`` spawned processes.

    Args:
        fn: a picklable (module-level) function of one task.
        tasks: picklable task arguments.
        workers: number of processes (>= 1).
        ordered: yield results in task order; ``False``: as they complete.
        initializer: run once in each worker before its first task.

    Raises:
        WorkerError: a worker died (e.g. it could not start), instead of a hang.
    """
    if _inside_worker_bootstrap():
        # a worker re-importing a script without a main guard: leave quietly, so that
        # the parent reports the problem once
        raise SystemExit(1)
    with ProcessPoolExecutor(
        workers, mp_context=mp.get_context("spawn"), initializer=initializer
    ) as pool:
        try:
            if ordered:
                yield from pool.map(fn, tasks)
            else:
                for future in as_completed([pool.submit(fn, t) for t in tasks]):
                    yield future.result()
        except BrokenProcessPool:
            raise WorkerError(_WHY) from None
