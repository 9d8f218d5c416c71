"""Sweeps that outgrow one process run on Dask: a distributed.LocalCluster on this
machine (the default cluster, `--workers N`) or an existing cluster (`--scheduler
ADDRESS`). The comparison's runs and the tuning's trials (`run_tasks`) are Dask tasks;
without either option they run one after the other in this process, with the same
figures."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from sprayarm.errors import InputError

T = TypeVar("T")


@contextmanager
def dask_client(*, workers: int = 1, scheduler: str | None = None, processes: bool = True) -> Iterator[Any]:
    """A distributed.Client for the sweep, closed on exit; None (run here) when workers is
    1 and no scheduler is named. workers: processes of a LocalCluster (one thread each;
    processes=False: threads of this process instead, for small tests); scheduler: the
    address of a running cluster's scheduler (e.g. tcp://10.0.0.5:8786)."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InputError(f"workers: {workers!r} is not valid; expected a whole number >= 1")
    if scheduler is None and workers == 1:
        yield None
        return
    try:
        import distributed
    except ImportError as err:  # pragma: no cover - the extra is missing
        raise InputError(
            "--workers/--scheduler need Dask's distributed: pip install 'sprayarm[sweep]'"
        ) from err
    dask: Any = distributed  # its API is only partly typed
    if scheduler is not None:
        try:
            client = dask.Client(scheduler, timeout="10s")
        except (OSError, TimeoutError, ValueError) as err:
            raise InputError(f"scheduler: {scheduler!r}: no Dask scheduler answered there ({err})") from err
        try:
            yield client
        finally:
            client.close()
        return
    cluster = dask.LocalCluster(
        n_workers=workers, threads_per_worker=1, processes=processes, dashboard_address=None
    )
    client = dask.Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run_tasks(
    client: Any,
    function: Callable[..., T],
    arguments: Sequence[tuple[Any, ...]],
    done: Callable[[int, T], None] | None = None,
) -> list[T]:
    """function(*args) for each tuple of arguments, the results in their order: here one
    after the other (client None), or as tasks of a Dask client (dask_client), each
    submitted at once and not cached (pure=False: a task may write, e.g. an Optuna trial).
    done(index, result) is called as each finishes (in the order they finish on Dask).
    function must be a module-level function of its arguments alone, so that it gives
    the same results here and on a worker."""
    if client is None:
        results = []
        for index, args in enumerate(arguments):
            results.append(function(*args))
            if done is not None:
                done(index, results[-1])
        return results
    import distributed

    as_completed: Any = distributed.as_completed  # its API is only partly typed
    futures = [client.submit(function, *args, pure=False) for args in arguments]
    index_of = {future.key: index for index, future in enumerate(futures)}
    for future in as_completed(futures):
        if done is not None:
            done(index_of[future.key], future.result())
    return [future.result() for future in futures]
