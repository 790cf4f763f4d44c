"""Joining messages that travel different ways: an item waits, in arrival order, for the messages with its
id, each at most until its deadline.

A module often holds one message until others with the same id arrive on other ports: a reading until the
state that says where it was taken, a decision until the state and the truth of the same command. The
:class:`Join` holds the items and the messages by id::

    join = Join(needs=("pose",), key=lambda item: item.command_id, release=publish, wait_s=1.0)
    join.offer("pose", state.command_id, state)   # a message with an id has arrived
    join.add(item)                                 # released at once when everything is there
    join.expire()                                  # in the periodic update: release what waited too long

``release(item, found)`` gets the messages found for the item's id (``found["pose"]``; a missing one is
absent from ``found``); messages of the streams in ``also`` are kept and handed over the same way, but
not waited for. Items are released in arrival order, so none overtakes an earlier one; an item
whose key is ``None`` needs nothing. The messages kept per need are bounded (``keep``, oldest dropped). All
calls come from one thread (a module's), so there is no lock.
"""

from __future__ import annotations

import time
from collections import OrderedDict, deque
from collections.abc import Callable, Hashable, Iterator, Sequence
from typing import Any, Generic, TypeVar

from tactile_mw.errors import ConfigError

ItemT = TypeVar("ItemT")

#: What a released item comes with: the messages found for its id, by need.
Found = dict[str, Any]


class Join(Generic[ItemT]):
    def __init__(
        self,
        needs: Sequence[str],
        key: Callable[[ItemT], Hashable | None],
        release: Callable[[ItemT, Found], None],
        wait_s: float,
        *,
        also: Sequence[str] = (),
        keep: int = 256,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if wait_s < 0 or keep < 1:
            raise ConfigError(f"a join needs wait_s >= 0 and keep >= 1 (got {wait_s}, {keep})")
        self.needs = tuple(needs)
        #: Messages kept and handed over with an item when there, but not waited for.
        self.also = tuple(also)
        self._key = key
        self._release = release
        self.wait_s = wait_s
        self.keep = keep
        self._clock = clock
        self._messages: dict[str, OrderedDict[Hashable, Any]] = {
            need: OrderedDict() for need in (*self.needs, *self.also)
        }
        self._waiting: deque[tuple[float, ItemT]] = deque()
        #: Items released at their deadline without everything they waited for.
        self.expired = 0

    # -- messages -------------------------------------------------------------------------------------
    def offer(self, need: str, key: Hashable, message: Any) -> None:
        """A message with id ``key`` has arrived for ``need``: keep it and release what it completes."""
        kept = self._store(need)
        kept[key] = message
        kept.move_to_end(key)
        while len(kept) > self.keep:
            kept.popitem(last=False)
        self._release_ready()

    def get(self, need: str, key: Hashable) -> Any:
        """The message kept for ``need`` with id ``key``, or ``None``."""
        return self._store(need).get(key)

    def has(self, need: str, key: Hashable) -> bool:
        return key in self._store(need)

    def _store(self, need: str) -> OrderedDict[Hashable, Any]:
        kept = self._messages.get(need)
        if kept is None:
            known = ", ".join((*self.needs, *self.also)) or "nothing"
            raise ConfigError(f"this join keeps {known}, not {need!r}")
        return kept

    # -- items ----------------------------------------------------------------------------------------
    def add(self, item: ItemT) -> None:
        """Wait for the item's messages; released at once when nothing is waiting and all are there."""
        self._waiting.append((self._clock() + self.wait_s, item))
        self._release_ready()

    def expire(self) -> None:
        """Release, in order, the items whose deadline has passed, with whatever was found for them."""
        now = self._clock()
        while self._waiting and (self._waiting[0][0] <= now or self._complete(self._waiting[0][1])):
            _, item = self._waiting.popleft()
            if not self._complete(item):
                self.expired += 1
            self._release(item, self._found(item))

    def __iter__(self) -> Iterator[ItemT]:
        """The items waiting, oldest first."""
        return (item for _, item in self._waiting)

    def __len__(self) -> int:
        return len(self._waiting)

    def clear(self) -> None:
        self._waiting.clear()

    def _release_ready(self) -> None:
        # In arrival order: an item never overtakes an earlier one still waiting.
        while self._waiting and self._complete(self._waiting[0][1]):
            _, item = self._waiting.popleft()
            self._release(item, self._found(item))

    def _complete(self, item: ItemT) -> bool:
        key = self._key(item)
        return key is None or all(key in self._messages[need] for need in self.needs)

    def _found(self, item: ItemT) -> Found:
        key = self._key(item)
        if key is None:
            return {}
        return {need: kept[key] for need, kept in self._messages.items() if key in kept}
