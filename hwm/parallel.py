"""Parallel map over worker processes with a progress bar; a crashed worker is an error, not a hang.

Ctrl-C: only the main process decides. Workers ignore SIGINT (a terminal sends it to the whole process group),
the first Ctrl-C stops scheduling (pending items are cancelled), gives the items in flight ``grace`` seconds to
finish, terminates the workers still running and raises :class:`Interrupted` after one line on stderr that says
how to resume; a second Ctrl-C terminates them at once. The functions mapped here keep their own results (an
episode file, a staged episode, a shard), so a rerun of the same command resumes after the finished ones.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any

from tqdm import tqdm

from hwm.errors import HwmError

GRACE_SECONDS = 2.0  # how long items in flight may finish after a Ctrl-C before their workers are terminated
RESUME = "run the same command again to resume"


class Interrupted(KeyboardInterrupt):
    """A Ctrl-C that has been handled: results so far are saved and the message (already printed) says how to
    resume. A KeyboardInterrupt, so every caller that catches one (and ``hwm``'s exit status 130) still works."""


def interrupted(message: str) -> Interrupted:
    """Print the one line about an interruption on stderr and return the exception to raise."""
    print(message, file=sys.stderr, flush=True)
    return Interrupted(message)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


class StopRequest:
    """Ctrl-C as a request to stop at a safe point: the first SIGINT only sets ``requested`` (the code polls it);
    a second one calls ``on_second`` and raises KeyboardInterrupt at once.

    Installed only in the main thread (where Python runs signal handlers) and only where SIGINT is not ignored
    (a job started in the background with nohup keeps ignoring it)."""

    def __init__(self, on_second: Callable[[], None] | None = None):
        self.requested = False
        self.on_second = on_second
        self._old: Any = None
        self._installed = False

    def __enter__(self) -> StopRequest:
        if _main_thread() and signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
            self._old = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._old)
            self._installed = False

    def _handle(self, signum: int, frame: object) -> None:
        if self.requested:
            if self.on_second:
                self.on_second()
            raise KeyboardInterrupt
        self.requested = True


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    # Processes started in here inherit an ignored SIGINT (an ignored disposition survives exec, and Python then
    # installs no KeyboardInterrupt handler), so a Ctrl-C while a worker is still importing prints no traceback.
    # A Ctrl-C in this window (the submit loop, milliseconds) is lost.
    if not _main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _exit_with_parent(parent: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:  # re-parented: the main process was killed, so its work is orphaned
            os._exit(1)


def _init_worker(parent: int, initializer: Callable[[], None] | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the main process decides what a Ctrl-C stops
    # Without this, workers of a killed run finish their queued jobs (minutes of episodes) in the background.
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    if initializer:
        initializer()


def _terminate(processes: Iterable[Any]) -> None:
    # SIGKILL, not SIGTERM: a worker inside native code (MuJoCo, EGL, torch) may take seconds to act on a SIGTERM,
    # and what it was doing is abandoned anyway (results are written atomically, so nothing partial is left).
    procs = [p for p in processes if p.is_alive()]
    for p in procs:
        p.kill()
    # A killed process's memory can take a second or two to be freed on a busy machine; it is reaped later.
    deadline = time.monotonic() + 0.5
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))


def _finished(futures: list[Future]) -> int:
    return sum(f.done() and not f.cancelled() and f.exception() is None for f in futures)


def parallel_map(fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 2, desc: str = "",
                 initializer: Callable[[], None] | None = None, total: int | None = None,
                 grace: float = GRACE_SECONDS) -> Iterator[Any]:
    """Yield ``fn(item)`` as items finish (any order). ``workers <= 1`` runs in this process.

    ``fn`` should save its own result (see the module doc): on Ctrl-C this raises :class:`Interrupted`, and the
    results of items that finished are not all yielded first."""
    items = list(items)
    n = total if total is not None else len(items)
    bar = tqdm(total=n, desc=desc, dynamic_ncols=True)
    try:
        if workers <= 1:
            yield from _serial(fn, items, initializer, bar, n)
        else:
            yield from _pooled(fn, items, workers, desc, initializer, bar, n, grace)
    finally:
        bar.close()


def _serial(fn: Callable[[Any], Any], items: list[Any], initializer: Callable[[], None] | None, bar: tqdm,
            n: int) -> Iterator[Any]:
    if initializer:
        initializer()
    # In this process there is nothing to wait for: a Ctrl-C abandons the item in progress at once (results are
    # written atomically, so it leaves no partial file).
    for item in items:
        try:
            result = fn(item)
        except Interrupted:
            raise
        except KeyboardInterrupt:
            bar.close()
            raise interrupted(f"interrupted after {bar.n} of {n} (finished ones are kept): {RESUME}") from None
        yield result
        bar.update(1)


def _stop(pool: ProcessPoolExecutor, futures: list[Future], processes: list[Any], grace: float) -> None:
    """Cancel what is queued, give the items in flight ``grace`` seconds, terminate the workers still running.
    Once done, a later call returns at once (a call during the grace period, from a second Ctrl-C, still goes
    ahead and terminates the workers)."""
    if getattr(pool, "_hwm_stopped", False):
        return
    # The pool's own manager cancels the queued items: a future cancelled behind its back makes the manager
    # fail (InvalidStateError) once the workers are terminated.
    pool.shutdown(wait=False, cancel_futures=True)
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline and not all(f.done() or f.running() for f in futures):
        time.sleep(0.02)
    if grace > 0:
        wait([f for f in futures if not f.done()], timeout=grace)
    _terminate(processes)
    pool._hwm_stopped = True  # type: ignore[attr-defined]


def _pooled(fn: Callable[[Any], Any], items: list[Any], workers: int, desc: str,
            initializer: Callable[[], None] | None, bar: tqdm, n: int, grace: float) -> Iterator[Any]:
    # spawn, not fork: MuJoCo's GL contexts and torch's threads do not survive a fork.
    pool = ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_worker,
                               initargs=(os.getpid(), initializer))
    queue = iter(items)
    futures: list[Future] = []

    def submit() -> Future | None:
        # One item per worker at a time, not the whole list: the pool hands submitted items to its workers
        # ahead of time, beyond cancelling, so a Ctrl-C would still run up to 2 x workers + 1 of them.
        item = next(queue, _END)
        if item is _END:
            return None
        futures.append(pool.submit(fn, item))
        return futures[-1]

    with _sigint_ignored():  # the first submits start the workers
        pending = {f for f in (submit() for _ in range(workers)) if f is not None}
    processes = list(pool._processes.values())
    # The second Ctrl-C terminates the workers from the handler itself: the KeyboardInterrupt it raises may land
    # in the caller's code, and the interpreter would then wait for the workers at exit.
    stop = StopRequest(on_second=lambda: _stop(pool, futures, processes, grace=0))
    clean = False
    try:
        with stop:
            while pending and not stop.requested:
                # Short waits, so that a Ctrl-C (which only sets a flag) is seen within 0.2 s.
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                for fut in done:
                    result = fut.result()
                    if not stop.requested and (nxt := submit()) is not None:
                        pending.add(nxt)  # before yielding: the worker need not wait for the caller
                    yield result
                    bar.update(1)
                    if stop.requested:
                        break
            if stop.requested:
                # A second Ctrl-C during the grace period raises here: its handler has stopped the workers.
                with contextlib.suppress(KeyboardInterrupt):
                    _stop(pool, futures, processes, grace)
                bar.close()  # first, so the line is not drawn into the progress bar
                raise interrupted(f"interrupted after {_finished(futures)} of {n} (finished ones are kept): "
                                  f"{RESUME}")
        clean = True
    except BrokenProcessPool:
        raise HwmError(f"{desc or 'a worker'}: a worker process died (out of memory, or a crash in a "
                       "native library); finished results are kept, rerun to resume") from None
    finally:
        if not clean:
            # An error, a Ctrl-C or a caller that stopped reading: nothing queued runs any more, and the items
            # in flight are not waited for (their workers may be in the middle of a minute-long item).
            _stop(pool, futures, processes, grace=0)
        pool.shutdown(wait=True, cancel_futures=True)


_END = object()
