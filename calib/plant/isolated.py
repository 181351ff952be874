"""Run an FMU experiment where it can be killed: a child process with a deadline per call.

An FMU is native code: it can hang in ``doStep`` or take the process down with ``abort()`` or a
segfault, and no Python ``try`` can contain either. :class:`IsolatedWorker` keeps one child
Python process per family (started on first use, reused for every experiment, restarted after
a death), sends it one call at a time over a pipe and waits at most the call's timeout. A call
that overruns kills the child and raises :class:`~calib.errors.ExperimentTimeout`; a child that
dies raises :class:`~calib.errors.SimulationError` "fmu crashed (signal N, NAME)". Either way
the caller's process, and a sweep running in it, goes on.

The child is a fresh interpreter (``python -m calib.plant.isolated``), not a fork, so it works
the same under the local pool, Dask workers (daemonic processes may not fork children through
multiprocessing) and the plain CLI. It builds its object once from ``factory(*args)`` and exits
when its stdin closes, so it never outlives the process that started it.
"""

from __future__ import annotations

import os
import pickle
import select
import shutil
import signal
import struct
import subprocess
import sys
import tempfile
import time
from typing import Any

from calib.errors import CalibError, ExperimentTimeout, SimulationError

_HEADER = struct.Struct("<Q")

STARTUP_TIMEOUT = 300.0
"""Seconds a child may take to start (imports, building its object, ``warm()``); not part of any
experiment's timeout, which runs from the moment the child is ready."""


def _send(fd: int, obj: Any) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_HEADER.pack(len(data)) + data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_exact(fd: int, n: int, deadline: float | None) -> bytes | None:
    """n bytes from fd, None at end of file; ExperimentTimeout-free: returns b"" when the deadline passes."""
    chunks, got = [], 0
    while got < n:
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                return b""
            ready, _, _ = select.select([fd], [], [], left)
            if not ready:
                return b""
        chunk = os.read(fd, n - got)
        if not chunk:
            return None
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


def signal_name(number: int) -> str:
    try:
        return signal.Signals(number).name
    except ValueError:
        return f"signal {number}"


TMP_PREFIX = "calib-isolated-"
"""Prefix of the folder each child gets as its TMPDIR (its FMU extraction goes there)."""


class IsolatedWorker:
    """One child process holding ``factory(*args)``; :meth:`call` runs one of its methods.

    ``label`` names the FMU in messages. The child is started on the first call and after every
    death or timeout, so one bad experiment costs one restart, not the rest of the sweep.
    """

    def __init__(self, factory: str, args: tuple = (), label: str = "FMU"):
        self.factory = factory
        self.args = tuple(args)
        self.label = label
        self._proc: subprocess.Popen | None = None
        self._tmp = ""
        self._finalizer = None

    def __getstate__(self) -> dict[str, Any]:  # a copy in another process starts its own child
        return {"factory": self.factory, "args": self.args, "label": self.label, "_proc": None, "_tmp": "",
                "_finalizer": None}

    # -- lifetime ----------------------------------------------------------------------------------

    def _start(self) -> None:
        # The child's FMU extraction goes into a folder of ours, removed even when the child is killed.
        self._tmp = tempfile.mkdtemp(prefix=TMP_PREFIX)
        env = dict(os.environ, TMPDIR=self._tmp)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "calib.plant.isolated"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            env=env, close_fds=True,
        )
        # multiprocessing's finalizer, not weakref.finalize: a pool's workers leave through
        # os._exit, which skips atexit (each left its child's folder behind), but they run these.
        from multiprocessing.util import Finalize

        self._finalizer = Finalize(self, _stop, args=(self._proc, self._tmp), exitpriority=10)
        _send(self._proc.stdin.fileno(), (self.factory, self.args))
        try:
            ready = self._reply(time.monotonic() + STARTUP_TIMEOUT, STARTUP_TIMEOUT, "starting")
        except (KeyboardInterrupt, SystemExit, MemoryError):
            self._kill()  # an unread "ready" would answer the next call
            raise
        if ready != "ready":  # pragma: no cover - the protocol's first reply
            raise SimulationError(f"the experiment process of {self.label} did not start: {ready!r}", fmu=self.label)

    def ensure_started(self) -> None:
        """Start the child unless it runs (after a death, a new one): its start-up is no call's time."""
        if self._proc is None or self._proc.poll() is not None:
            if self._proc is not None:
                self._kill()
            self._start()

    def close(self) -> None:
        """Stop the child (it is restarted by the next call)."""
        if self._finalizer is not None:
            self._finalizer()
        self._proc, self._finalizer, self._tmp = None, None, ""

    def _kill(self) -> int | None:
        proc = self._proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.kill()
        code = proc.wait()
        self.close()
        return code

    # -- calls ---------------------------------------------------------------------------------------

    def call(self, method: str, *args: Any, timeout: float | None = None, **kwargs: Any) -> Any:
        """``getattr(obj, method)(*args, **kwargs)`` in the child, within ``timeout`` seconds.

        Exceptions raised there are raised here (CalibError subclasses keep their class).
        """
        self.ensure_started()
        proc = self._proc
        started = time.monotonic()
        deadline = None if timeout is None else started + float(timeout)
        try:
            _send(proc.stdin.fileno(), (method, args, kwargs))
        except (BrokenPipeError, OSError):
            pass  # the child died at start-up; its exit status says why below
        try:
            return self._reply(deadline, timeout, "running")
        except (KeyboardInterrupt, SystemExit, MemoryError):
            # Interrupted while the child works: its reply would answer the next call. Stop it.
            self._kill()
            raise

    def _reply(self, deadline: float | None, timeout: float | None, doing: str) -> Any:
        fd = self._proc.stdout.fileno()
        header = _read_exact(fd, _HEADER.size, deadline)
        body = _read_exact(fd, _HEADER.unpack(header)[0], deadline) if header else header
        if body == b"" or header == b"":
            self._kill()
            raise ExperimentTimeout(
                f"timeout: {self.label} gave no result within {timeout:g} s; the experiment was stopped"
                if doing == "running" else f"timeout: the experiment process of {self.label} did not start "
                f"within {timeout:g} s",
                fmu=self.label, time=float("nan"), status="timeout",
            )
        if body is None:
            code = self._kill()
            if code is not None and code < 0:
                raise SimulationError(f"fmu crashed (signal {-code}, {signal_name(-code)}) in {self.label}",
                                      fmu=self.label, status=f"signal {-code}")
            raise SimulationError(f"fmu crashed (the process exited with status {code}) in {self.label}",
                                  fmu=self.label, status=f"exit {code}")
        kind, value = pickle.loads(body)
        if kind == "ok":
            return value
        if isinstance(value, BaseException):
            raise value
        raise SimulationError(str(value), fmu=self.label)


def _stop(proc: subprocess.Popen, tmp: str) -> None:
    try:
        if proc.poll() is None:
            proc.stdin.close()  # the child's signal to leave
            try:
                proc.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for stream in (proc.stdin, proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _serve() -> None:
    """The child's loop: build the object, then answer calls until stdin closes."""
    import importlib

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops us
    reply_fd = os.dup(1)
    os.dup2(2, 1)  # anything the FMU or a library prints goes to stderr, never into the replies
    request_fd = 0
    first = _read_exact(request_fd, _HEADER.size, None)
    if not first:
        return
    factory, args = pickle.loads(_read_exact(request_fd, _HEADER.unpack(first)[0], None))
    module, _, name = factory.partition(":")
    try:
        obj = getattr(importlib.import_module(module), name)(*args)
        warm = getattr(obj, "warm", None)
        if callable(warm):
            warm()  # imports the first experiment would pay for, outside its timeout
        failure = None
    except Exception as exc:  # reported on the first call, which is where the caller looks
        obj, failure = None, exc
    _send(reply_fd, ("ok", "ready"))
    while True:
        header = _read_exact(request_fd, _HEADER.size, None)
        if not header:
            return
        method, cargs, ckwargs = pickle.loads(_read_exact(request_fd, _HEADER.unpack(header)[0], None))
        try:
            if failure is not None:
                raise failure
            reply = ("ok", getattr(obj, method)(*cargs, **ckwargs))
        except Exception as exc:
            reply = ("error", exc if isinstance(exc, CalibError) else f"{type(exc).__name__}: {exc}")
        try:
            _send(reply_fd, reply)
        except (pickle.PicklingError, TypeError, AttributeError) as exc:
            _send(reply_fd, ("error", f"the result of {method} could not be sent back: {exc}"))


def _main() -> None:
    try:
        _serve()
    except BrokenPipeError:
        pass  # the parent left during a call: nobody reads the reply
    finally:
        # The parent removes our folder when it stops us; a parent that was killed (a pool's
        # worker terminated when a run stops early, or kill -9) cannot, so we do, on leaving.
        tmp = os.environ.get("TMPDIR", "")
        if os.path.basename(tmp.rstrip("/")).startswith(TMP_PREFIX):
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    _main()
