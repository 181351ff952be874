"""Where plants run: a local process pool or a Dask cluster, behind one small interface.

An executor's ``run(tasks)`` yields ``(task, outcome, attempts)`` as plants finish, where the
outcome is a :class:`~calib.dataset.task.PlantResult` or a :class:`Crash` (the worker process
died on every allowed attempt), and ``None`` about every ``TICK`` seconds while plants run, so
the sweep loop can refresh its progress display. The sweep loop that stores results and reports progress is the
same for both executors.

Workers receive :class:`~calib.dataset.task.PlantTask` objects (specs and plain arrays), build
the family once per process and run with one BLAS/OpenMP thread each. ``run(tasks, fn, key)``
runs any picklable per-plant function the same way (the validations use it).
"""

from __future__ import annotations

import contextlib
import os
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator

from calib.dataset.task import PlantTask, run_plant
from calib.errors import ConfigError

THREAD_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "BLIS_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
"""Environment of worker processes: one thread each, the processes are the parallelism."""


TICK = 1.0
"""Seconds between progress ticks while no plant finishes."""
STOP_GRACE = 5.0
"""Seconds a stopped run waits for each terminated worker (then kills it) and for the pool's manager thread."""

PRELOAD = ["calib.dataset.task", "calib.problems", "numpy", "pandas", "pyarrow.parquet", "scipy.optimize"]
"""Modules the local pool's fork server imports once for all its workers."""


def _instance(task: PlantTask) -> int:
    return task.instance


@dataclass(frozen=True)
class Crash:
    """A plant whose worker process died on every attempt."""

    reason: str


@contextlib.contextmanager
def _thread_env() -> Iterator[None]:
    # Worker processes are spawned lazily while tasks are submitted: keep the variables set
    # for the whole run so every (re)spawned worker starts with one BLAS thread.
    saved = {key: os.environ.get(key) for key in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    try:
        yield
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _init_worker(driver: int) -> None:
    import signal
    import threading

    os.environ.update(THREAD_ENV)
    # Ctrl-C is the driver's to handle (it stops the workers); a worker whose driver died
    # (kill -9 of the run) exits instead of finishing a plant nobody will store. The driver,
    # not the parent, is watched: workers are children of the fork server, which lives on as
    # long as they do.
    signal.signal(signal.SIGINT, signal.SIG_IGN)

    def watch() -> None:
        import time

        while True:
            time.sleep(1.0)
            try:
                os.kill(driver, 0)
            except ProcessLookupError:
                os._exit(3)
            except PermissionError:  # pragma: no cover - pid reused by another user's process
                os._exit(3)

    threading.Thread(target=watch, name="calib-parent-watch", daemon=True).start()
    import sys

    if "torch" in sys.modules:  # torch, if a family uses it, reads its own thread count
        sys.modules["torch"].set_num_threads(1)


class LocalExecutor:
    """A pool of worker processes on this machine (forked from a clean fork server).

    A worker that dies (segfault, ``os._exit``, out of memory) breaks the whole pool, and the
    pool cannot say which task killed it. Plants in flight at such a crash become suspects and
    rerun alone, one at a time, where a crash is attributable: a plant is retried ``retries``
    times after its first attributable crash, then reported as a :class:`Crash`.
    """

    def __init__(self, workers: int | None = None, retries: int = 2):
        self.workers = int(workers or os.cpu_count() or 1)
        if self.workers < 1:
            raise ConfigError(f"workers must be >= 1, got {workers}")
        if retries < 0:
            raise ConfigError(f"retries must be >= 0, got {retries}")
        self.retries = retries

    def describe(self) -> dict:
        return {"executor": "local", "workers": self.workers, "retries": self.retries}

    def _pool(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        # Workers fork from a server that imported the heavy modules once, so a pool rebuilt
        # after a crash starts in milliseconds, not seconds; the server itself is a clean process
        # started with the one-thread environment (see _thread_env).
        context = multiprocessing.get_context("forkserver")
        context.set_forkserver_preload(PRELOAD)
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=context, initializer=_init_worker,
                                   initargs=(os.getpid(),))

    def run(self, tasks: Iterable[Any], fn: Callable[[Any], Any] = run_plant,
            key: Callable[[Any], int] = _instance,
            on_death: Callable[[list[Any], str], None] | None = None) -> Iterator[tuple[Any, Any, int] | None]:
        """Yield (task, fn(task) or a Crash, attempts) as tasks finish, None at every idle tick.
        ``key`` names a task in the crash bookkeeping (a plant number); ``on_death(in_flight,
        reason)`` hears of every worker death, with the tasks that were running."""
        from concurrent.futures import FIRST_COMPLETED, wait
        from concurrent.futures.process import BrokenProcessPool

        queue = deque(tasks)
        suspects: deque[PlantTask] = deque()
        crashes: dict[int, int] = {}
        last_error: dict[int, str] = {}
        inflight: dict = {}
        with _thread_env():
            pool = self._pool()
            try:
                while queue or suspects or inflight:
                    source, limit = (suspects, 1) if suspects else (queue, self.workers)
                    while source and len(inflight) < limit:
                        try:
                            future = pool.submit(fn, source[0])
                        except BrokenProcessPool:
                            break  # a running plant just killed the pool; handled below
                        inflight[future] = source.popleft()
                    done, _ = wait(list(inflight), timeout=TICK, return_when=FIRST_COMPLETED)
                    if not done:
                        yield None
                        continue
                    if any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                        # Every other future of a broken pool fails too; collect them all.
                        wait(list(inflight))
                        done = set(inflight)
                    crashed = []
                    for future in done:
                        task = inflight.pop(future)
                        error = future.exception()
                        if error is None:
                            yield task, future.result(), crashes.get(key(task), 0) + 1
                        elif isinstance(error, BrokenProcessPool):
                            crashed.append(task)
                            last_error[key(task)] = str(error) or "worker process died"
                        else:
                            raise error
                    if not crashed:
                        continue
                    if on_death:
                        on_death(list(crashed), last_error[key(crashed[0])])
                    # The broken pool SIGTERMs its surviving workers and joins them; kill them
                    # outright first, so the join never waits on one that is slow to die.
                    for process in list(getattr(pool, "_processes", {}).values()):
                        process.kill()
                    pool.shutdown(wait=True, cancel_futures=True)
                    pool = self._pool()
                    if len(crashed) == 1:
                        task = crashed[0]
                        k = key(task)
                        crashes[k] = crashes.get(k, 0) + 1
                        if crashes[k] > self.retries:
                            yield task, Crash(
                                f"worker process died {crashes[k]} times running this plant ({last_error[k]})"
                            ), crashes[k]
                        else:
                            suspects.append(task)
                    else:
                        suspects.extend(crashed)
            except BaseException:
                # Interrupted or failed: stop the plants in flight now rather than let them run on.
                processes = list(getattr(pool, "_processes", {}).values())
                manager = getattr(pool, "_executor_manager_thread", None)
                pool.shutdown(wait=False, cancel_futures=True)
                for process in processes:
                    process.terminate()
                # Let the pool's manager thread finish before the error goes up: left running, it
                # closes its wake-up pipe while the interpreter's exit hook writes to it, and a
                # one-line error gains an EBADF traceback (Python 3.11's _python_exit race).
                for process in processes:
                    process.join(STOP_GRACE)
                    if process.is_alive():
                        process.kill()
                if manager is not None:
                    manager.join(STOP_GRACE)
                raise
            else:
                pool.shutdown(wait=True)


def _warm_plugin():
    from distributed import WorkerPlugin

    class WarmWorker(WorkerPlugin):
        """Import what plants need when a worker (re)starts, as the local fork server does."""

        name = "calib-dataset-warm"

        def setup(self, worker) -> None:
            import importlib

            for module in PRELOAD:
                importlib.import_module(module)

    return WarmWorker()


class DaskExecutor:
    """Plants on a Dask cluster: an existing scheduler, or a local cluster of worker processes.

    Dask reruns a task whose worker died on another worker; after ``retries`` such deaths the
    scheduler gives up on it (KilledWorker), which is reported as a :class:`Crash`. On a local
    cluster we set that limit; an existing scheduler applies its own
    ``distributed.scheduler.allowed-failures``.
    """

    def __init__(self, scheduler: str | None = None, workers: int | None = None, retries: int = 2,
                 connect_timeout: float = 10.0):
        if (scheduler is None) == (workers is None):
            raise ConfigError("a Dask executor needs either a scheduler address or a number of local workers")
        if workers is not None and workers < 1:
            raise ConfigError(f"--dask-workers must be >= 1, got {workers}")
        self.scheduler = scheduler
        self.workers = workers
        self.retries = retries
        self.connect_timeout = connect_timeout

    def describe(self) -> dict:
        return {"executor": "dask", "scheduler": self.scheduler, "dask_workers": self.workers, "retries": self.retries}

    @contextlib.contextmanager
    def _client(self):
        import dask
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                client = Client(self.scheduler, timeout=f"{self.connect_timeout}s")
            except OSError as exc:
                raise ConfigError(f"cannot reach the Dask scheduler at {self.scheduler}: {exc}") from None
            with client:
                yield client
            return
        # One task per worker at a time, so a worker's death is blamed on the plant it ran only.
        config = {"distributed.scheduler.allowed-failures": self.retries, "distributed.scheduler.worker-saturation": 1.0}
        with dask.config.set(config):
            cluster = LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                env=dict(THREAD_ENV),
                silence_logs=40,  # logging.ERROR: a killed worker is reported by us, once
            )
            try:
                with Client(cluster) as client:
                    yield client
            finally:
                _close_cluster(cluster)

    def run(self, tasks: Iterable[Any], fn: Callable[[Any], Any] = run_plant,
            key: Callable[[Any], int] = _instance,
            on_death: Callable[[list[Any], str], None] | None = None) -> Iterator[tuple[Any, Any, int] | None]:
        """As :meth:`LocalExecutor.run`; a task and its result travel to and from the workers by pickle
        (Dask retries a task whose worker died itself: ``on_death`` hears of the last death only)."""
        from distributed import wait
        from distributed.scheduler import KilledWorker

        tasks = list(tasks)
        if not tasks:
            return
        with _thread_env(), self._client() as client:
            client.register_plugin(_warm_plugin())
            futures = {
                client.submit(fn, task, key=f"plant-{key(task)}-{os.urandom(4).hex()}", pure=False): task
                for task in tasks
            }
            while futures:
                try:
                    done, _ = wait(list(futures), timeout=TICK, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    yield None
                    continue
                for future in done:
                    task = futures.pop(future)
                    try:
                        result = future.result()
                    except KilledWorker as exc:
                        if on_death:
                            on_death([task], f"{type(exc).__name__}: {exc}")
                        yield task, Crash(
                            f"Dask worker process died on every allowed attempt running this plant ({type(exc).__name__}: {exc})"
                        ), self.retries + 1
                        continue
                    finally:
                        future.release()
                    yield task, result, 1


def make_executor(workers: int | None = None, scheduler: str | None = None, dask_workers: int | None = None,
                  retries: int = 2):
    """The executor a sweep uses: Dask when a scheduler or a Dask worker count is given."""
    if scheduler is not None and dask_workers is not None:
        raise ConfigError("give either --scheduler (an existing Dask cluster) or --dask-workers (a local one), not both")
    if scheduler is not None or dask_workers is not None:
        if workers is not None:
            raise ConfigError("--workers is for the local process pool; with Dask the cluster's workers run the plants")
        return DaskExecutor(scheduler=scheduler, workers=dask_workers, retries=retries)
    return LocalExecutor(workers=workers, retries=retries)


def run_tasks(tasks: list[Any], fn: Callable[[Any], Any], key: Callable[[Any], int], *, workers: int | None = None,
              scheduler: str | None = None, dask_workers: int | None = None,
              on_tick: Callable[[], None] | None = None) -> Iterator[tuple[Any, Any]]:
    """Yield (task, fn(task) or a Crash) as tasks finish: in this process when one worker
    suffices (no pool to start), else on a local pool that survives a dying worker, or on Dask.

    ``on_tick()`` is called about every ``TICK`` seconds while tasks run (to refresh a progress
    display from the workers' heartbeat files); in this process it runs on a timer thread."""
    distributed = scheduler is not None or dask_workers is not None
    if not distributed:
        workers = os.cpu_count() or 1 if workers is None or workers <= 0 else workers
        if workers == 1 or len(tasks) <= 1:
            for task in tasks:
                with _ticking(on_tick):
                    outcome = fn(task)
                yield task, outcome
            return
        workers = min(workers, len(tasks))
    executor = make_executor(workers=None if distributed else workers, scheduler=scheduler, dask_workers=dask_workers)
    runner = executor.run(tasks, fn=fn, key=key)
    try:
        for item in runner:
            if item is not None:
                yield item[0], item[1]
            elif on_tick is not None:
                on_tick()
    finally:
        runner.close()  # stops the workers now if the caller leaves early


@contextlib.contextmanager
def _ticking(on_tick: Callable[[], None] | None) -> Iterator[None]:
    """Call ``on_tick`` every TICK seconds on a daemon thread while the body runs."""
    if on_tick is None:
        yield
        return
    import threading

    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(TICK):
            on_tick()

    thread = threading.Thread(target=loop, name="calib-progress-tick", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


CLOSE_TIMEOUT = 30.0
"""Seconds a local Dask cluster may take to close before its worker processes are killed."""


def _close_cluster(cluster: Any) -> None:
    """Close a local cluster; kill worker processes that do not exit in time.

    After a worker was killed, distributed 2024.1 can wait forever joining the restarted worker
    process when the cluster closes (seen in the lowest-version CI suite), which would hang the
    sweep after all its plants were saved.
    """
    import multiprocessing

    try:
        cluster.close(timeout=CLOSE_TIMEOUT)
    except TimeoutError:
        for child in multiprocessing.active_children():
            if "Dask Worker" in child.name:
                child.kill()
