"""Hand the newest item from one thread to another: a slow consumer skips stale items, never queues them.

The supervisor node's tracks decoder takes the newest tracks message; the perception worker keeps each camera's
newest colour/depth pair (it puts and takes them itself; a lifecycle transition clears them from the executor
thread). An item replaced before it is taken is returned by ``put`` so the caller counts it (dropped as
superseded, not lost silently).
"""
from __future__ import annotations

import threading
from typing import Generic, Optional, TypeVar

T = TypeVar("T")


class LatestSlot(Generic[T]):
    """A one-item mailbox: ``put`` replaces (and returns) an untaken item; ``take`` waits for one."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._item: Optional[T] = None
        self._closed = False

    def put(self, item: T) -> Optional[T]:
        with self._cond:
            old, self._item = self._item, item
            self._cond.notify_all()
            return old

    def take(self, timeout_s: Optional[float] = None) -> Optional[T]:
        """The newest item (removing it), or None after ``timeout_s`` or once closed."""
        with self._cond:
            self._cond.wait_for(lambda: self._item is not None or self._closed, timeout_s)
            item, self._item = self._item, None
            return item

    def close(self) -> None:
        """Wake every waiting ``take``; later takes return what is left, then None at once."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()

    @property
    def closed(self) -> bool:
        return self._closed


class OldestOfLatest(Generic[T]):
    """One newest-wins slot per key (a camera), handed over oldest stamp first: the perception worker serves
    several cameras in stamp order, and a camera whose pair waits is never starved by a faster one.

    ``put(key, stamp_s, item)`` replaces (and returns) that key's untaken item; ``take`` waits for any and
    returns the one with the oldest stamp."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._items: dict[str, tuple[float, T]] = {}
        self._closed = False

    def put(self, key: str, stamp_s: float, item: T) -> Optional[T]:
        with self._cond:
            old = self._items.get(key)
            self._items[key] = (stamp_s, item)
            self._cond.notify_all()
            return None if old is None else old[1]

    def take(self, timeout_s: Optional[float] = None, key: Optional[str] = None) -> Optional[T]:
        """The pending item with the oldest stamp, or ``key``'s (removing it), or None after ``timeout_s`` or
        once closed."""
        with self._cond:
            self._cond.wait_for(lambda: (key in self._items if key is not None else self._items) or self._closed,
                                timeout_s)
            if key is not None:
                found = self._items.pop(key, None)
                return None if found is None else found[1]
            if not self._items:
                return None
            oldest = min(self._items, key=lambda k: self._items[k][0])
            return self._items.pop(oldest)[1]

    def clear(self) -> None:
        with self._cond:
            self._items.clear()

    def close(self) -> None:
        """Wake every waiting ``take``; later takes return what is left, then None at once."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
