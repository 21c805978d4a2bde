"""Parallel map over worker processes with a progress bar; a crashed worker is an error, not a hang."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import Any

from tqdm import tqdm

from hwm.errors import HwmError


def _exit_with_parent(parent: int) -> None:
    while True:
        time.sleep(1.0)
        if os.getppid() != parent:  # re-parented: the main process was killed, so its work is orphaned
            os._exit(1)


def _init_worker(parent: int, initializer: Callable[[], None] | None) -> None:
    # Without this, workers of a killed run finish their queued jobs (minutes of episodes) in the background.
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()
    if initializer:
        initializer()


def parallel_map(fn: Callable[[Any], Any], items: Iterable[Any], workers: int = 2, desc: str = "",
                 initializer: Callable[[], None] | None = None, total: int | None = None) -> Iterator[Any]:
    """Yield ``fn(item)`` as items finish (any order). ``workers <= 1`` runs in this process."""
    items = list(items)
    bar = tqdm(total=total if total is not None else len(items), desc=desc, dynamic_ncols=True)
    if workers <= 1:
        if initializer:
            initializer()
        for item in items:
            yield fn(item)
            bar.update(1)
        bar.close()
        return
    # spawn, not fork: MuJoCo's GL contexts and torch's threads do not survive a fork.
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_init_worker,
                             initargs=(os.getpid(), initializer)) as pool:
        futures = [pool.submit(fn, item) for item in items]
        try:
            for fut in as_completed(futures):
                yield fut.result()
                bar.update(1)
        except BrokenProcessPool:
            raise HwmError(f"{desc or 'a worker'}: a worker process died (out of memory, or a crash in a "
                           "native library); finished results are kept, rerun to resume") from None
        finally:
            bar.close()
