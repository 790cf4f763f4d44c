"""The compiled hot path (tactile_mw/_fast.c) decides everything exactly as the Python code does.

Each test runs the same input through both and compares the outcomes: frame bytes, decoded values, the
error and its reason, sequence numbers, counters, what a handler saw.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Annotated, Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from tactile_mw import messages
from tactile_mw.errors import DecodeError, MessageError, PortError
from tactile_mw.messages import Array, Message
from tactile_mw.node import Node
from tactile_mw.ports import Fifo, Publisher, SeenWindow, Subscriber
from tests.conftest import wait_until

COMPILED = messages.COMPILED


class Reading(Message):
    schema_name = "test.fast.Reading"
    taxels: Annotated[np.ndarray, Array("uint8", (None, None))]
    pressure: Annotated[np.ndarray, Array("float32", (None,))]
    label: str = ""
    gain: float = 1.0
    flag: bool | int = False
    note: str | None = None


class Tagged(Message):
    """A list among the plain fields: never cached, every frame takes the Python path."""

    schema_name = "test.fast.Tagged"
    pressure: Annotated[np.ndarray, Array("float32", (None,))]
    tags: list[str] = []


class Loose(Message):
    schema_name = "test.fast.Loose"
    values: Annotated[np.ndarray, Array("float64", None, allow_nonfinite=True)]


class Bare(Message):
    """No arrays at all: a frame ends with its header."""

    schema_name = "test.fast.Bare"
    count: int = 0
    name: str = ""


def test_the_compiled_hot_path_is_built_and_loaded() -> None:
    # `make install` builds it on every machine this project supports; the pure path is the fallback.
    if os.environ.get("TMW_PURE_PYTHON", "") not in ("", "0"):
        assert COMPILED is None
    else:
        assert COMPILED is not None, "tactile_mw._fast did not build: run `make install` and read its output"
        # A failed rebuild leaves the last good one in place: the module loaded must be built from this source.
        source = os.path.join(os.path.dirname(messages.__file__), "_fast.c")
        assert os.path.getmtime(COMPILED.__file__) >= os.path.getmtime(source), (
            "tactile_mw._fast is older than _fast.c: its rebuild failed; run `python setup.py build_ext "
            "--inplace` to see why"
        )


pytestmark = pytest.mark.skipif(COMPILED is None, reason="runs only beside the compiled hot path")


def python_codec(cls: type[Message]) -> Any:
    return cls._codec


def compiled_codec(cls: type[Message]) -> Any:
    return cls._codec.compiled()


def outcome(fn: Any, *args: Any) -> object:
    """What a call came to: the value, or the kind of error with its reason or message."""
    try:
        return ("ok", fn(*args))
    except DecodeError as exc:
        return ("DecodeError", exc.reason)
    except MessageError as exc:
        return ("MessageError", str(exc))


def message_view(msg: Message) -> object:
    """Everything a decoded message holds, comparable with ==."""
    values = {
        name: (value.dtype.str, value.shape, value.tobytes(), value.flags.aligned, value.flags.writeable)
        if isinstance(value, np.ndarray)
        else value
        for name, value in msg.__dict__.items()
    }
    return (type(msg), values, list(msg.__dict__), msg.__pydantic_fields_set__, msg.__pydantic_extra__)


def decided(cls: type[Message], decode: Any, data: bytes) -> object:
    result = outcome(decode, data)
    if result[0] == "ok":
        return ("ok", message_view(result[1]))  # type: ignore[index]
    return result


scalars = {
    "label": st.text(max_size=12),
    "gain": st.floats(allow_nan=False, allow_infinity=False, width=64),
    "flag": st.one_of(st.booleans(), st.integers(-3, 3)),
    "note": st.one_of(st.none(), st.text(max_size=4)),
}


@st.composite
def readings(draw: st.DrawFn) -> Reading:
    rows = draw(st.integers(0, 3))
    cols = draw(st.integers(0, 4))
    taxels = draw(hnp.arrays(np.uint8, (rows, cols)))
    pressure = draw(hnp.arrays(np.float32, draw(st.integers(0, 3)), elements=st.floats(-5, 5, width=32)))
    fields = {name: draw(strategy) for name, strategy in scalars.items() if draw(st.booleans())}
    return Reading(taxels=taxels, pressure=pressure, **fields)


@settings(max_examples=150, deadline=None)
@given(st.lists(readings(), min_size=1, max_size=4), st.integers(0, 2**64 - 1), st.floats(0, 2e9))
def test_compiled_and_python_encoders_write_the_same_bytes(
    batch: list[Reading], seq: int, stamp: float
) -> None:
    # Several in a row: the compiled encoder remembers the last header and must notice every change.
    for msg in batch:
        assert compiled_codec(Reading).encode(msg, seq, stamp) == python_codec(Reading).encode(
            msg, seq, stamp
        )


@st.composite
def any_message(draw: st.DrawFn) -> Message:
    """A message of any of the test types, with random values."""
    kind = draw(st.sampled_from(["reading", "tagged", "loose", "bare"]))
    if kind == "reading":
        return draw(readings())
    if kind == "tagged":
        pressure = draw(hnp.arrays(np.float32, draw(st.integers(0, 3)), elements=st.floats(-5, 5, width=32)))
        return Tagged(pressure=pressure, tags=draw(st.lists(st.text(max_size=3), max_size=3)))
    if kind == "loose":
        shape = draw(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3))
        return Loose(values=draw(hnp.arrays(np.float64, shape)))
    return Bare(count=draw(st.integers(-(2**40), 2**40)), name=draw(st.text(max_size=8)))


@st.composite
def damaged_frames(draw: st.DrawFn) -> tuple[type[Message], bytes, bytes, str | None]:
    """(type, the whole frame, the frame as damaged, the reason it must be refused for; None if intact)."""
    msg = draw(any_message())
    frame = python_codec(type(msg)).encode(
        msg, draw(st.integers(0, 2**64 - 1)), draw(st.floats(0, 2e9)), draw(st.integers(0, 2**64 - 1))
    )
    damage = draw(st.sampled_from(["intact", "truncated", "padded", "repeated"]))
    if damage == "truncated":
        return type(msg), frame, frame[: draw(st.integers(0, len(frame) - 1))], "truncated"
    if damage == "padded":
        return type(msg), frame, frame + draw(st.binary(min_size=1, max_size=64)), "trailing-bytes"
    if damage == "repeated":
        return type(msg), frame, frame * draw(st.integers(2, 4)), "trailing-bytes"
    return type(msg), frame, frame, None


@settings(max_examples=400, deadline=None)
@given(damaged_frames(), st.booleans())
def test_both_decoders_refuse_every_cut_padded_or_repeated_frame_for_its_reason(
    case: tuple[type[Message], bytes, bytes, str | None], warm: bool
) -> None:
    cls, frame, payload, reason = case
    outcomes = []
    for decode in (compiled_codec(cls).decode, python_codec(cls).decode):
        cls._codec.forget()
        if warm:  # the whole frame's header known: the cached paths see the damaged one first
            compiled_codec(cls).decode(frame)
        outcomes.append(decided(cls, decode, payload))
    assert outcomes[0] == outcomes[1]
    if reason is None:
        assert outcomes[0][0] == "ok"  # type: ignore[index]
    else:
        assert outcomes[0] == ("DecodeError", reason)
        assert outcome(messages.decode_frame, payload) == ("DecodeError", reason)  # tmw echo, the recorder


def frame_prefix(seq: int, source: int) -> bytes:
    """The part of a frame a SeenWindow reads: seq at bytes 8-15, source at 24-31."""
    return (
        messages.MAGIC
        + (0).to_bytes(4, "little")
        + seq.to_bytes(8, "little")
        + bytes(8)
        + (source.to_bytes(8, "little"))
    )


seqs = st.one_of(st.integers(0, 300), st.integers(2**64 - 200, 2**64 - 1))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 70), seqs, st.booleans()), max_size=400))
def test_compiled_and_python_seen_windows_decide_alike(steps: list[tuple[int, int, bool]]) -> None:
    # Up to 71 publishers for a window of 64: eviction of the least recent is exercised too.
    fast, slow = COMPILED.SeenWindow(), SeenWindow()
    for publisher, seq, record in steps:
        frame = frame_prefix(seq, publisher * 0x9E3779B97F4A7C15 % 2**64)
        method = "admit" if record else "peek"
        assert getattr(fast, method)(frame) == getattr(slow, method)(frame)


def test_a_known_layout_is_encoded_and_decoded_without_the_python_code(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    msg = Reading(taxels=np.ones((2, 2), np.uint8), pressure=np.ones(1, np.float32), label="x")
    frame = compiled_codec(Reading).encode(msg, 1, 1.0)
    compiled_codec(Reading).decode(frame)

    def python_path(*args: object) -> None:
        raise AssertionError("the compiled codec went back to the Python code")

    for name in ("encode", "decode", "head_of"):
        monkeypatch.setattr(Reading._codec, name, python_path)
    assert compiled_codec(Reading).encode(msg, 2, 3.0)[24:] == frame[24:]
    assert compiled_codec(Reading).decode(frame).label == "x"


def test_uncacheable_plain_fields_take_the_python_path_alike() -> None:
    for tags in (["a"], [], ["a", "b"], ["a"]):
        msg = Tagged(pressure=np.ones(2, np.float32), tags=tags)
        frame = compiled_codec(Tagged).encode(msg, 1, 2.0)
        assert frame == python_codec(Tagged).encode(msg, 1, 2.0)
        assert compiled_codec(Tagged).decode(frame).tags == tags


def test_equal_values_of_another_type_or_rank_get_their_own_header() -> None:
    # True == 1 and shapes (2,) and (2, 1) share a prefix: neither may reuse the other's header.
    base = Reading(taxels=np.ones((1, 1), np.uint8), pressure=np.ones(1, np.float32))
    for flag in (True, 1, True, 0, False):
        msg = base.model_copy(update={"flag": flag})
        assert compiled_codec(Reading).encode(msg, 1, 1.0) == python_codec(Reading).encode(msg, 1, 1.0)
    for shape in [(2,), (2, 1), (2, 1, 1), (2,), (1, 2)]:
        msg = Loose(values=np.ones(shape))
        assert compiled_codec(Loose).encode(msg, 1, 1.0) == python_codec(Loose).encode(msg, 1, 1.0)


def test_compiled_encoder_refuses_what_the_python_one_refuses() -> None:
    msg = Reading(taxels=np.zeros((1, 1), np.uint8), pressure=np.zeros(1, np.float32))
    for seq, stamp in [(-1, 1.0), (2**64, 1.0), (1, float("nan")), (1, float("inf"))]:
        fast = outcome(compiled_codec(Reading).encode, msg, seq, stamp)
        slow = outcome(python_codec(Reading).encode, msg, seq, stamp)
        assert fast == slow and fast[0] == "MessageError"


def test_arrays_that_need_converting_or_copying_are_encoded_alike() -> None:
    base = Reading(taxels=np.arange(12, dtype=np.uint8).reshape(3, 4), pressure=np.ones(2, np.float32))
    odd = [
        base.model_copy(update={"taxels": base.taxels.T}),  # not C-contiguous
        base.model_copy(update={"pressure": np.ones(2, ">f4")}),  # swapped byte order
        base.model_copy(update={"pressure": np.ones(2, np.float64)}),  # another dtype: converted
        base,
    ]
    for msg in odd + odd[::-1]:
        assert compiled_codec(Reading).encode(msg, 3, 1.5) == python_codec(Reading).encode(msg, 3, 1.5)


GOOD = python_codec(Reading).encode(
    Reading(
        taxels=np.arange(6, dtype=np.uint8).reshape(2, 3),
        pressure=np.array([0.5, 1.5], np.float32),
        label="x",
    ),
    7,
    2.5,
)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, len(GOOD) - 1), st.integers(0, 255), st.integers(0, len(GOOD)), st.booleans())
def test_compiled_and_python_decoders_decide_alike_on_damaged_frames(
    index: int, value: int, length: int, warm: bool
) -> None:
    damaged = bytearray(GOOD)
    damaged[index] = value
    payload = bytes(damaged)[:length]
    outcomes = []
    for decode in (compiled_codec(Reading).decode, python_codec(Reading).decode):
        Reading._codec.forget()
        if warm:  # GOOD's header known on both: the cached paths take every frame that shares it
            compiled_codec(Reading).decode(GOOD)
        outcomes.append(decided(Reading, decode, payload))
    assert outcomes[0] == outcomes[1]


def test_non_finite_values_are_refused_or_kept_as_each_type_says() -> None:
    good = Reading(taxels=np.zeros((1, 1), np.uint8), pressure=np.ones(2, np.float32))
    frame = python_codec(Reading).encode(good, 1, 1.0)
    nan_frame = frame[:-4] + np.array([np.nan], np.float32).tobytes()
    for codec in (compiled_codec(Reading), python_codec(Reading)):
        codec.decode(frame)  # the header is known: the cached path must still look at the values
        assert outcome(codec.decode, nan_frame) == ("DecodeError", "invalid")
    loose = python_codec(Loose).encode(Loose(values=np.array([np.inf, np.nan])), 1, 1.0)
    for _ in range(2):
        out = compiled_codec(Loose).decode(loose)
        assert np.isinf(out.values[0]) and np.isnan(out.values[1])


def test_a_decoded_message_is_a_real_model() -> None:
    msg = compiled_codec(Reading).decode(GOOD)
    again = compiled_codec(Reading).decode(GOOD)
    assert message_view(msg) == message_view(python_codec(Reading).decode(GOOD))
    assert not msg.taxels.flags.writeable  # a view of the received bytes, as np.ndarray gives
    msg.label = "mine"
    msg.__pydantic_fields_set__.discard("label")
    assert again.label == "x" and "label" in again.__pydantic_fields_set__  # nothing is shared
    assert Reading.model_validate(msg.model_dump()).label == "mine"


# ------------------------------------------------------------------------------------------ ports


def sample_reading(i: int) -> Reading:
    return Reading(taxels=np.full((2, 2), i, np.uint8), pressure=np.array([i], np.float32), flag=i)


def test_publishers_send_alike_on_both_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    sent: dict[str, list[bytes]] = {"compiled": [], "python": []}
    fast = Publisher(None, "k", "/fast", Reading, sink=sent["compiled"].append)
    monkeypatch.setattr(messages, "COMPILED", None)
    slow = Publisher(None, "k", "/slow", Reading, sink=sent["python"].append)
    assert type(fast.publish) is not type(slow.publish)  # one compiled, one a Python method
    assert fast.source != slow.source and 0 not in (fast.source, slow.source)
    slow.source = fast.source  # each publisher has an id of its own; the same here, for equal frames
    stamped = [sample_reading(i).model_copy(update={"stamp": 10.0 + i}) for i in range(5)]
    assert [fast.publish(m) for m in stamped] == [slow.publish(m) for m in stamped] == [1, 2, 3, 4, 5]
    assert sent["compiled"] == sent["python"]
    assert {messages.decode_frame(frame).source for frame in sent["compiled"]} == {fast.source}
    assert fast.stats.as_dict() == slow.stats.as_dict() and fast.stats.published == 5
    fast.publish(sample_reading(0))  # stamp 0: now, as on the Python path
    assert sent["compiled"][-1][16:24] != bytes(8)
    for pub in (fast, slow):
        with pytest.raises(PortError, match="carries test.fast.Reading, not Loose"):
            pub.publish(Loose(values=np.zeros(1)))  # type: ignore[arg-type]
        pub.close()
        with pytest.raises(PortError, match="closed"):
            pub.publish(sample_reading(1))


def test_inline_subscribers_deliver_reject_and_survive_alike(
    hot_path: str, caplog: pytest.LogCaptureFixture
) -> None:
    seen: list[int] = []

    def handler(msg: Reading) -> None:
        if msg.flag == 2:
            raise RuntimeError("a handler bug")
        seen.append(int(msg.flag))

    sub = Subscriber(None, "k", "/in", Reading, callback=handler, inline=True)
    assert (sub._receiver is not None) == (hot_path == "compiled")
    frames = [messages.encode(sample_reading(i), seq=i + 1, stamp=1.0) for i in range(5)]
    with caplog.at_level(logging.WARNING, logger="tactile_mw.ports"):
        for i, frame in enumerate(frames):
            sub.inject(frame)
            if i == 1:
                sub.inject(b"garbage, twice")
                sub.inject(frame[:-1])
    assert seen == [0, 1, 3, 4]
    assert sub.stats.as_dict() == {
        "received": 7,
        "delivered": 5,
        "dropped": 0,
        "published": 0,
        "rejected": {"not-a-frame": 1, "truncated": 1},
    }
    assert "callback failed" in caplog.text and "a handler bug" in caplog.text
    sub.close()
    sub.inject(frames[0])
    assert seen == [0, 1, 3, 4]  # nothing is delivered once closed


def test_buffered_subscribers_screen_and_read_alike(hot_path: str) -> None:
    sub = Subscriber(None, "k", "/buf", Reading, Fifo(depth=8))
    other = messages.encode(Loose(values=np.zeros(2)), seq=1, stamp=1.0)

    class Sample:
        key_expr = "k"  # the port's own key; str() of it is what the port compares

        def __init__(self, data: bytes) -> None:
            self.payload = type("Payload", (), {"to_bytes": staticmethod(lambda: data)})()

    deliver = sub._sample_handler  # what Zenoh calls for each sample
    for data in [messages.encode(sample_reading(1)), other, b"junk", messages.encode(sample_reading(3))]:
        deliver(Sample(data))
    assert sub.pending() == 2  # the two foreign samples never took a place in the buffer
    assert [int(sub.read(timeout=1.0).flag) for _ in range(2)] == [1, 3]
    assert sub.stats.rejected == {"wrong-schema": 1, "not-a-frame": 1}
    assert sub.stats.received == 4 and sub.stats.delivered == 2


def test_counts_kept_in_c_and_in_python_add_up() -> None:
    sub = Subscriber(None, "k", "/count", Reading, callback=lambda msg: None, inline=True)
    frame = messages.encode(sample_reading(1))
    for _ in range(3):
        sub.inject(frame)
    assert sub._receiver.received == 3 and sub.stats.received == 3
    sub.stats.received += 2  # as Python code counts, with the C counts standing
    sub.inject(frame)
    assert sub.stats.received == 6 and sub.stats.delivered == 4
    assert sub.stats.as_dict()["received"] == 6 and "received': 6" in repr(sub.stats)


def test_a_reused_frame_buffer_never_changes_under_a_put() -> None:
    # With a put that copies (Zenoh's), one buffer serves every frame; a publish made while a put is
    # still running (another thread's) must leave that put's frame alone.
    seen: list[tuple[bytes, bytes]] = []
    nested = False

    def put(frame: bytearray) -> None:
        nonlocal nested
        before = bytes(frame)
        if not nested:
            nested = True
            sender(sample_reading(9))
        seen.append((before, bytes(frame)))

    sender = COMPILED.Sender(Reading._codec.compiled(), put, lambda msg: None, put_copies=True)
    for i in range(3):
        sender(sample_reading(i).model_copy(update={"stamp": 1.0}))
    assert all(before == after for before, after in seen)
    decoded = [Reading._codec.decode(after) for _, after in seen]
    assert [(m.seq, int(m.flag)) for m in decoded] == [(2, 9), (1, 0), (3, 1), (4, 2)]
    assert sender.published == 4


def test_the_receiver_reads_a_changed_sample_type_afresh() -> None:
    # The compiled receiver keeps the descriptors it found on a sample's type; a change to the type must
    # be seen at once, as Python's own attribute lookup sees it.
    class Sample:
        key_expr = property(lambda self: "k")
        payload = property(lambda self: self._payload)

        def __init__(self, data: bytes) -> None:
            self._payload = type("Payload", (), {"to_bytes": staticmethod(lambda: data)})()

    got: list[int] = []
    sub = Subscriber(None, "k", "/keys", Reading, callback=lambda msg: got.append(int(msg.flag)), inline=True)
    frames: list[bytes] = []
    pub = Publisher(None, "k", "/keys", Reading, sink=frames.append)
    for i in range(3):
        pub.publish(sample_reading(i))
    sub._sample_handler(Sample(frames[0]))
    sub._sample_handler(Sample(frames[1]))
    Sample.key_expr = property(lambda self: "k/**")  # type: ignore[assignment]
    sub._sample_handler(Sample(frames[2]))
    assert got == [0, 1] and sub.stats.rejected == {"wildcard-key": 1}


def test_zenohs_threads_keep_their_python_state_between_samples(network: Any) -> None:
    # The compiled receiver runs on Zenoh's own threads and keeps each one's Python thread state: a
    # thread-local set by one sample is still there for the next on that thread. Without it every sample
    # would build and drop a thread state, which costs a stream three quarters of its rate.
    if COMPILED is None:
        pytest.skip("tactile_mw._fast is not built (test_the_compiled_hot_path_is_built_and_loaded says why)")
    per_thread = threading.local()
    seen: list[tuple[int, int]] = []
    all_in = threading.Event()
    count = 200

    def on_reading(msg: Reading) -> None:
        per_thread.samples = getattr(per_thread, "samples", 0) + 1
        seen.append((threading.get_native_id(), per_thread.samples))
        if len(seen) == count:
            all_in.set()

    with Node("fast-receiver", network) as receiving, Node("fast-sender", network) as sending:
        receiving.subscriber("/fast/readings", Reading, Fifo(depth=count), callback=on_reading, inline=True)
        publisher = sending.publisher("/fast/readings", Reading)
        assert wait_until(lambda: publisher.has_subscribers, 10.0)
        for i in range(count):
            publisher.publish(sample_reading(i))
        assert all_in.wait(20.0), f"{len(seen)} of {count} readings arrived"
    threads = {thread for thread, _ in seen}
    assert threading.get_native_id() not in threads
    # Each thread counted every sample it took, from its first to its last.
    for thread in threads:
        counts = [n for t, n in seen if t == thread]
        assert counts == list(range(1, len(counts) + 1))


ARRAY_CONSTRAINTS = [
    Array("float32", (None, 3)),
    Array("float64", None),
    Array("float64", (2,), allow_nonfinite=True),
    Array("uint8", (2, None)),
    Array("int16", ()),
    Array("complex64", (None,)),
    Array("float16", (None,)),
]


@st.composite
def array_values(draw: st.DrawFn) -> object:
    """Values a user passes for an array field: right and wrong dtypes, shapes, byte orders and layouts,
    non-finite floats, array subclasses and plain lists."""
    dtype = draw(st.sampled_from(["<f4", ">f4", "<f8", "<u1", "<i2", "<i8", "<c8", "<f2", "bool"]))
    shape = draw(st.sampled_from([(), (0,), (2,), (3,), (2, 3), (4, 3), (2, 1), (1, 2, 3)]))
    value = draw(hnp.arrays(np.dtype(dtype), shape))  # NaN and infinity included for floats
    kind = draw(st.sampled_from(["array", "strided", "matrix", "list"]))
    if kind == "strided" and value.ndim:
        return np.repeat(value, 2, axis=-1)[..., ::2]
    if kind == "matrix":
        return value.view(type("Sub", (np.ndarray,), {}))
    if kind == "list":
        return value.tolist()
    return value


@given(array_values(), st.sampled_from(range(len(ARRAY_CONSTRAINTS))))
@settings(max_examples=400, deadline=None)
def test_the_compiled_array_check_decides_as_the_python_one(value: object, which: int) -> None:
    # A message's array field is checked by the compiled ArrayCheck, which passes the common case through
    # and hands everything else to Array.check: both must take and refuse the same values alike.
    constraint = ARRAY_CONSTRAINTS[which]

    def checked(check: Any) -> object:
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # casts that overflow: refused as non-finite
                result = check(value)
        except ValueError as exc:
            return ("refused", str(exc))
        return ("ok", result is value, result.dtype.str, result.shape, result.tobytes())

    python = checked(lambda v: constraint.check(v, "values"))

    def fallback(v: object, info: object) -> np.ndarray:
        return constraint.check(v, "values")

    compiled = COMPILED.ArrayCheck(
        constraint.np_dtype, constraint.shape, not constraint.allow_nonfinite, fallback
    )
    assert checked(lambda v: compiled(v, None)) == python


def test_a_full_fifos_frames_wait_beside_it_for_block_s_then_go() -> None:
    # The compiled buffer never waits in push (Zenoh's thread): frames that find a Fifo full wait beside
    # it, in order, at most depth of them; a pop lets the oldest in; one whose time is up is dropped,
    # counted and reported. With block_s 0 a full Fifo drops the new frame at once.
    reported: list[int] = []
    buffer = COMPILED.Buffer(2, False, 0.2, lambda: reported.append(1))
    for frame in (b"a", b"b", b"c", b"d", b"e"):
        buffer.push(frame)
    assert (len(buffer), buffer.received, buffer.dropped, len(reported)) == (4, 5, 1, 1)  # "e": no place
    assert [buffer.pop(0), buffer.pop(0)] == [b"a", b"b"]  # each pop let one waiting frame in
    buffer.push(b"f")
    assert len(buffer) == 3
    time.sleep(0.3)  # past block_s: "f", still waiting, has had its time
    assert [buffer.pop(0), buffer.pop(0), buffer.pop(0)] == [b"c", b"d", None]
    assert (buffer.dropped, len(reported)) == (2, 2)
    at_once = COMPILED.Buffer(1, False, 0.0, lambda: reported.append(1))
    at_once.push(b"x")
    at_once.push(b"y")
    assert (len(at_once), at_once.dropped, at_once.pop(0)) == (1, 1, b"x")
