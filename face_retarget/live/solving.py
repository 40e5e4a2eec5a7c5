"""The optimiser's loop without ROS: solve only the newest target, never a backlog.

Targets arrive at up to 60 Hz and a solve takes longer than a frame, so `NewestWorker` keeps
only the newest item and a thread handles whatever is newest when it is free: no backlog ever
builds up. A handler that raises is reported (`on_error`) and the worker goes on with the next
item: one failing solve must not silence the node. Where each solve starts (the warm start) is
the method's business: `method.streaming`.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Generic, TypeVar, cast

T = TypeVar('T')


class NewestWorker(Generic[T]):
    """A thread that runs `handle` on the newest submitted item, one at a time.

    `prepare` runs first in the thread (a slow warm-up that must not hold up the caller).
    Exceptions from `prepare` or `handle` go to `on_error(exception)`; the thread carries on.
    """

    def __init__(self, handle: Callable[[T], None], on_error: Callable[[Exception], None],
                 prepare: Callable[[], None] | None = None) -> None:
        self._handle, self._on_error, self._prepare = handle, on_error, prepare
        self._cond = threading.Condition()
        self._newest: T | None = None
        self._has_newest = False
        self._stop = False
        self._busy = False
        self.handled = 0   # items handled without an exception
        self.failed = 0    # items whose handler raised
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def submit(self, item: T) -> None:
        """Hand over a new item; one not yet started is replaced (never blocks)."""
        with self._cond:
            self._newest, self._has_newest = item, True
            self._cond.notify_all()

    @property
    def stopping(self) -> bool:
        """True once `close` was called: a handler should not publish any more."""
        return self._stop

    def idle(self) -> bool:
        """Nothing waiting and nothing being handled."""
        with self._cond:
            return not self._has_newest and not self._busy

    def _run(self) -> None:
        if self._prepare is not None:
            try:
                self._prepare()
            except Exception as exc:  # a failed warm-up: solves may still work (slower)
                self._on_error(exc)
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._has_newest or self._stop)
                if self._stop:
                    return
                item = cast(T, self._newest)  # set together with _has_newest
                self._newest, self._has_newest, self._busy = None, False, True
            try:
                self._handle(item)
                failed = False
            except Exception as exc:  # one failing item: report it, serve the next
                self._on_error(exc)
                failed = True
            with self._cond:
                self._busy = False
                self.failed += failed
                self.handled += not failed
                self._cond.notify_all()

    def close(self, timeout: float = 5.0) -> None:
        """Stop after the item being handled (if any); waits up to `timeout` s for it."""
        with self._cond:
            self._stop = True
            self._cond.notify_all()
        self._thread.join(timeout=timeout)
