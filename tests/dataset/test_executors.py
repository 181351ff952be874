"""The local worker pool: a run left early stops everything it started before the error goes up."""

from __future__ import annotations

import threading
import time

from calib.dataset.executors import run_tasks


def _pool_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if type(t).__name__ == "_ExecutorManagerThread" and t.is_alive()]


def test_a_run_left_early_leaves_no_pool_thread_running():
    """A sweep that stops on an error (a full disk) leaves run_tasks early. If the pool's manager
    thread were still running at interpreter exit, it could close its wake-up pipe while the exit
    hook writes to it, and the one-line error would end with an EBADF traceback."""
    before = set(_pool_threads())
    runner = run_tasks([0.1, 60.0, 60.0], time.sleep, key=lambda t: 0, workers=2)
    assert next(runner)[0] == 0.1
    runner.close()  # as an exception in the consumer does
    assert [t for t in _pool_threads() if t not in before] == []
