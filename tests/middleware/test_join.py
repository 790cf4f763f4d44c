"""The shared join: items wait, in arrival order, for the messages with their id, until a deadline."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import pytest

from tactile_mw.errors import ConfigError
from tactile_mw.join import Found, Join


@dataclass
class Item:
    name: str
    key: int | None


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def make(
    clock: Clock, needs: tuple[str, ...] = ("pose",), **kw: Any
) -> tuple[Join[Item], list[tuple[str, Found]]]:
    released: list[tuple[str, Found]] = []
    join: Join[Item] = Join(
        needs=needs,
        key=lambda item: item.key,
        release=lambda item, found: released.append((item.name, found)),
        wait_s=1.0,
        clock=clock,
        **kw,
    )
    return join, released


def test_an_item_whose_messages_are_there_goes_at_once() -> None:
    join, released = make(Clock())
    join.offer("pose", 7, (1.0, 2.0))
    join.add(Item("a", 7))
    assert released == [("a", {"pose": (1.0, 2.0)})] and len(join) == 0


def test_items_wait_for_their_message_and_never_overtake_an_earlier_one() -> None:
    join, released = make(Clock(), needs=("pose", "truth"))
    join.add(Item("a", 1))
    join.add(Item("b", 2))
    join.offer("pose", 2, "p2")
    join.offer("truth", 2, "t2")
    assert released == [], "b is complete but a, before it, is not"
    assert [item.name for item in join] == ["a", "b"]
    join.offer("pose", 1, "p1")
    join.offer("truth", 1, "t1")
    assert released == [("a", {"pose": "p1", "truth": "t1"}), ("b", {"pose": "p2", "truth": "t2"})]


def test_at_its_deadline_an_item_goes_with_what_was_found() -> None:
    clock = Clock()
    join, released = make(clock, needs=("pose", "truth"))
    join.add(Item("a", 1))
    join.offer("pose", 1, "p1")
    clock.now += 0.99
    join.expire()
    assert released == []
    clock.now += 0.02
    join.expire()
    assert released == [("a", {"pose": "p1"})] and join.expired == 1


def test_an_item_without_a_key_waits_for_nothing_and_also_streams_are_not_waited_for() -> None:
    join, released = make(Clock(), also=("truth",))
    join.offer("truth", 3, "t3")
    join.add(Item("none", None))
    join.add(Item("c", 3))
    assert released == [("none", {})]
    join.offer("pose", 3, "p3")
    assert released[-1] == ("c", {"pose": "p3", "truth": "t3"})
    assert join.get("truth", 3) == "t3" and join.has("pose", 3) and not join.has("pose", 4)


def test_messages_kept_are_bounded_and_an_unknown_stream_is_an_error() -> None:
    join, _ = make(Clock(), keep=2)
    for key in (1, 2, 3):
        join.offer("pose", key, key)
    assert not join.has("pose", 1) and join.has("pose", 2) and join.has("pose", 3)
    with pytest.raises(ConfigError, match="this join keeps pose, not 'truht'"):
        join.offer("truht", 1, None)
    with pytest.raises(ConfigError, match="wait_s >= 0"):
        make(Clock(), keep=0)
