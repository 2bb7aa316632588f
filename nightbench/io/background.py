"""One call on a background thread, for work that releases the GIL (file reads, hashlib, image decoding) while the
caller goes on: eval hashes the stacked predictions and decodes test images this way beside its scoring. A plain
thread rather than ``concurrent.futures``, whose import (with ``logging``) costs a command like eval ~8 ms."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class Background(Generic[T]):
    """``fn(*args)`` started on a daemon thread at construction; :meth:`result` waits for it and returns its value
    or raises its exception in the caller."""

    def __init__(self, fn: Callable[..., T], *args: Any) -> None:
        self._value: T | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._call, args=(fn, args), daemon=True)
        self._thread.start()

    def _call(self, fn: Callable[..., T], args: tuple) -> None:
        try:
            self._value = fn(*args)
        except BaseException as exc:  # handed to the caller by result()
            self._error = exc

    def join(self) -> None:
        """Wait for the call to end, keeping what it returned or raised; callers that are about to raise an error of
        their own call this first, so that no thread is still inside a C library (a decoder that has taken over
        file descriptor 2, say) when the error is printed and the interpreter exits."""
        self._thread.join()

    def result(self) -> T:
        self._thread.join()
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]
