"""The Dask cluster a sweep runs on: a local one, or the one at a scheduler's address.

:func:`dask_client` starts a ``LocalCluster`` of process workers (one thread each: Dr.Jit
spreads one render over the cores itself; its housekeeping slowed, :data:`QUIET_CLUSTER`, so
that it leaves the cores to the renders, and glibc's allocator left alone,
:data:`WORKER_ENVIRONMENT`) or connects to ``tcp://HOST:PORT`` within
:data:`SCHEDULER_TIMEOUT_S` for the whole handshake, and says how many worker processes
share each host; :func:`prepare_this_process` gives each worker process its share of the
host's cores. Nothing here knows what a sweep point is.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import logging
import multiprocessing
import os
import re
import socket
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from typing import TYPE_CHECKING

from .errors import PhongkitError
from .flip import available_cores  # (HDR-FLIP's default thread count counts them too)

if TYPE_CHECKING:
    from distributed import Client

__all__ = ["SCHEDULER_TIMEOUT_S", "available_cores", "check_scheduler_address",
           "current_worker", "dask_client", "prepare_this_process", "threads_per_task"]

#: How long to wait for a scheduler given with ``scheduler=``, for the whole handshake.
SCHEDULER_TIMEOUT_S = 5.0

_prepared_for: tuple | None = None

#: The local cluster's housekeeping, slowed down: with Dask's defaults an idle scheduler
#: and two idle workers take 19 % of one core (measured on 2 cores: the 20-ms event-loop
#: tick, the 10-ms statistical profiler, the 100-ms memory monitor and work stealing),
#: which a sweep's renders lose; with these, 2 %. No dashboard is served, so the profiles
#: and monitors have no reader.
QUIET_CLUSTER = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.scheduler.work-stealing-interval": "1s",
}

#: The environment Dask's nanny gives the worker processes it spawns: Dask's own defaults
#: (one OpenMP, MKL and OpenBLAS thread: Dr.Jit spreads a render over the cores itself)
#: without its MALLOC_TRIM_THRESHOLD_=65536. Setting that fixes glibc's mmap threshold at
#: 128 KiB, so every numpy temporary of an image is mapped, faulted in and unmapped again:
#: a point's metrics took 0.80 s instead of 0.35 s and its ladder 0.89 s instead of 0.64 s
#: (measured in one process, with and without the variable).
WORKER_ENVIRONMENT = {"distributed.nanny.pre-spawn-environ": {
    "OMP_NUM_THREADS": 1, "MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1}}


def prepare_this_process(variant: str | None, workers_per_host: Mapping[str, int]) -> None:
    """Once per worker process: Dr.Jit's thread count (and HDR-FLIP's) = cores / worker
    processes on this host (DRJIT_NUM_THREADS is not read here: use dr.set_thread_count),
    then the Mitsuba variant and phongkit's plugins."""
    global _prepared_for
    import drjit as dr

    from . import flip
    from .backend import init

    threads = threads_per_task(workers_per_host)
    if _prepared_for != (variant, threads):
        dr.set_thread_count(threads)
        flip.set_threads(threads)  # HDR-FLIP's exposures, on the same share
        init(variant)
        _prepared_for = (variant, threads)


def threads_per_task(workers_per_host: Mapping[str, int], running: int | None = None) -> int:
    """Dr.Jit threads for a task on this process's host: its cores shared by the worker
    processes there, or by ``running`` tasks when fewer run at once (the others wait)."""
    worker = current_worker()
    host = _host_of(worker.address) if worker is not None else socket.gethostname()
    sharing = max(1, workers_per_host.get(host, 1))
    if running is not None:
        sharing = max(1, min(sharing, running))
    return max(1, available_cores() // sharing)


def current_worker():  # noqa: ANN201 - a distributed.Worker, or None outside one
    try:
        from distributed import get_worker

        return get_worker()
    except (ImportError, ValueError):
        return None


def _host_of(address: str) -> str:
    return address.split("://")[-1].rsplit(":", 1)[0]


class _AbandonedCancelFilter(logging.Filter):
    """Drops one known, harmless log record of Dask's ``distributed.utils.sync``: Ctrl-C
    before its coroutine has started makes its ``cancel`` callback raise a NameError (its
    ``future`` is not yet assigned), which tornado logs with a traceback after the sweep's
    one line. Every other record passes."""

    def filter(self, record: logging.LogRecord) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        return not (isinstance(error, NameError) and "future" in str(error)
                    and "sync.<locals>.cancel" in record.getMessage())


_ABANDONED_CANCEL = _AbandonedCancelFilter()


class _HeartbeatIntoClosingSchedulerFilter(logging.Filter):
    """Drops one known, harmless log record of a local cluster's worker: a heartbeat in
    flight while the sweep closes the cluster (Ctrl-C, SIGTERM) meets the closing
    scheduler, and ``Worker.heartbeat`` logs the OSError with a traceback under the
    sweep's one line (seen in test_interrupt_keeps_finished_points). The local scheduler
    lives in the sweep's process: it goes away only with the sweep, which says why."""

    def filter(self, record: logging.LogRecord) -> bool:
        error = record.exc_info[1] if record.exc_info else None
        return not (isinstance(error, OSError) and record.getMessage().startswith(
            "Failed to communicate with scheduler during heartbeat"))


_HEARTBEAT_INTO_CLOSING = _HeartbeatIntoClosingSchedulerFilter()


@contextmanager
def dask_client(*, workers: int | None, scheduler: str | None, n_points: int
                ) -> Iterator[tuple[Client, dict[str, int]]]:
    """A client of a new LocalCluster (``workers`` process workers, one thread each) or
    of the cluster at ``scheduler``; with the number of worker processes per host."""
    import dask
    from distributed import Client, LocalCluster

    cluster = None
    # kept after the client: the callback may run while the process ends
    logging.getLogger("tornado.application").addFilter(_ABANDONED_CANCEL)
    earlier = set(multiprocessing.active_children())
    with dask.config.set({**QUIET_CLUSTER, **WORKER_ENVIRONMENT} if scheduler is None else {}):
        if scheduler is None:
            n = workers or max(1, min(available_cores(), n_points))
            # (the workers are spawned with this process's Dask configuration)
            # No dashboard; the scheduler's HTTP server (which Dask starts anyway) on a free
            # port of this host: on 8787, taken by another cluster, Dask warns.
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   dashboard_address="127.0.0.1:0",
                                   scheduler_kwargs={"dashboard": False},
                                   silence_logs=logging.ERROR,
                                   preload=[__name__])  # runs dask_setup in each worker
            client = Client(cluster)
        else:
            client = _connect(scheduler)
        try:
            yield client, _worker_processes_per_host(client)
        finally:
            client.close()
            if cluster is not None:
                try:
                    cluster.close()
                finally:
                    _end_worker_processes(earlier, WORKER_EXIT_S)


#: how long a closed local cluster's worker process may take to end before it is killed
WORKER_EXIT_S = 5.0
#: the name Dask's nanny gives the worker processes it starts
_WORKER_PROCESS_NAME = "Dask Worker process (from Nanny)"


def _end_worker_processes(earlier: set, grace_s: float) -> None:
    """Wait until the worker processes a local cluster started in this process have
    ended, killing those still alive after ``grace_s``: once the sweep reads what its
    points left on disk, no worker may still publish a point there. (Dask's close can
    return with a worker alive, e.g. after a timeout while killing it; a sweep stopped
    by SIGTERM then missed a point a worker published just after.) ``earlier``: this
    process's children before the cluster, which are not its own."""
    deadline = time.monotonic() + grace_s
    ours = [p for p in multiprocessing.active_children()
            if p not in earlier and p.name == _WORKER_PROCESS_NAME]
    for process in ours:
        process.join(max(0.0, deadline - time.monotonic()))
    for process in ours:
        if process.is_alive():
            process.kill()
            process.join(grace_s)


def dask_setup(worker: object) -> None:
    """Dask's preload hook, run in each worker process of the local cluster.

    It moves the worker out of the terminal's process group: Ctrl-C then reaches only the
    sweep, which closes the cluster, and not the workers, where Mitsuba would catch it and
    cut the running render short (its SIGINT handler cancels the render). It also keeps
    the worker's heartbeat into the closing scheduler out of the sweep's output."""
    logging.getLogger("distributed.worker").addFilter(_HEARTBEAT_INTO_CLOSING)
    try:
        os.setpgid(0, 0)
    except (AttributeError, OSError):  # not POSIX, or already a group leader
        pass


def check_scheduler_address(address: str) -> str:
    """``tcp://HOST:PORT`` (``HOST:PORT`` means tcp); anything else is an input error."""
    full = address if "://" in address else f"tcp://{address}"
    if not re.fullmatch(r"(tcp|tls|ws|wss|ucx)://[^\s/:]+:\d{1,5}", full):
        raise PhongkitError(f"--scheduler {address!r} is not a Dask scheduler address; give "
                            "tcp://HOST:PORT, e.g. tcp://127.0.0.1:8786")
    return full


async def _identity(address: str) -> dict:
    """Connect and ask the scheduler who it is: the handshake, answered or not."""
    from distributed.comm import connect

    comm = await connect(address, timeout=SCHEDULER_TIMEOUT_S)
    try:
        await comm.write({"op": "identity"})
        return await comm.read()
    finally:
        await comm.close()


def _answers_within(address: str, seconds: float) -> None:
    """Raise TimeoutError (or OSError) unless the scheduler at ``address`` answers within
    ``seconds``, all of it. (Client(timeout=) bounds the connect, not the handshake: a
    listener that accepts and never answers held it for as long as it stayed open.) Its
    own thread and event loop: the caller may be running one (Jupyter)."""
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        pool.submit(asyncio.run, asyncio.wait_for(_identity(address), seconds)).result()


def _connect(address: str) -> Client:
    from distributed import Client

    try:
        _answers_within(address, SCHEDULER_TIMEOUT_S)
        client = Client(address, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError) as e:
        raise PhongkitError(f"cannot reach the Dask scheduler at {address} within "
                            f"{SCHEDULER_TIMEOUT_S:g} s ({type(e).__name__}); start one with "
                            f"`dask scheduler`, or leave out --scheduler to run locally") \
            from None
    try:
        client.wait_for_workers(1, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError):
        client.close()
        raise PhongkitError(f"the Dask scheduler at {address} has no workers; start some "
                            f"with `dask worker {address} --nthreads 1`") from None
    return client


def _worker_processes_per_host(client: Client) -> dict[str, int]:
    try:
        workers = client.scheduler_info(n_workers=-1)["workers"]
    except TypeError:  # distributed before 2025 lists every worker without being asked
        workers = client.scheduler_info()["workers"]
    counts: dict[str, int] = {}
    for address in workers:
        host = _host_of(address)
        counts[host] = counts.get(host, 0) + 1
    return counts
