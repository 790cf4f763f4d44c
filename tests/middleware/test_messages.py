"""The codec: round trips, and every kind of bad sample rejected with a stable reason."""

from __future__ import annotations

import contextlib
import json
import struct
from typing import Annotated

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from pydantic import BaseModel, ValidationError

from tactile_mw.errors import DecodeError, MessageError, RegistryError
from tactile_mw.messages import (
    MAGIC,
    Array,
    Message,
    decode,
    decode_frame,
    encode,
    encode_frame,
    from_jsonable,
    message_type,
)

PREFIX = 32


class Grid(Message):
    schema_name = "test.Grid"
    schema_version = 2
    taxels: Annotated[np.ndarray, Array("uint8", (12, None))]
    pose: Annotated[np.ndarray, Array("float64", (3,))]
    label: str = ""
    gain: float = 1.0


class Nested(BaseModel):
    a: int
    b: list[float]


class WithNested(Message):
    schema_name = "test.WithNested"
    inner: Nested
    tags: list[str] = []


def grid(n: int = 100, fill: int = 7) -> Grid:
    return Grid(taxels=np.full((12, n), fill, np.uint8), pose=np.array([1.0, 2.0, 3.0]), label="x")


def test_round_trip_keeps_values_types_seq_and_stamp() -> None:
    msg = grid()
    out = decode(encode(msg, seq=42, stamp=12.5), Grid)
    assert out.seq == 42 and out.stamp == 12.5
    assert out.taxels.dtype == np.uint8 and out.taxels.shape == (12, 100)
    assert np.array_equal(out.taxels, msg.taxels)
    assert np.array_equal(out.pose, msg.pose)
    assert out.label == "x" and out.gain == 1.0


def test_nested_models_and_lists_travel_as_json() -> None:
    msg = WithNested(inner=Nested(a=1, b=[0.5, 1.5]), tags=["p", "q"])
    out = decode(encode(msg), WithNested)
    assert out.inner == msg.inner and out.tags == ["p", "q"]


def test_shape_and_dtype_are_checked_when_building() -> None:
    with pytest.raises(ValidationError, match="shape"):
        Grid(taxels=np.zeros((11, 100), np.uint8), pose=np.zeros(3))
    with pytest.raises(ValidationError, match="dtype"):
        Grid(taxels=np.zeros((12, 100), np.float64), pose=np.zeros(3))
    with pytest.raises(ValidationError, match="NaN"):
        Grid(taxels=np.zeros((12, 100), np.uint8), pose=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValidationError):
        Grid(taxels=np.zeros((12, 100), np.uint8), pose=np.zeros(3), gain=float("nan"))
    # A plain list whose values do not fit the dtype is refused with the field's name, not an OverflowError.
    with pytest.raises(ValidationError, match="'taxels' needs an array of uint8"):
        Grid(taxels=[[256] * 100] * 12, pose=np.zeros(3))


def test_wire_format_is_readable_without_the_library() -> None:
    """What docs/wire-format.md promises: magic, u32 length, u64 seq, f64 stamp, u64 source, JSON header,
    raw arrays end to end up to the frame's last byte."""
    payload = encode(grid(n=4, fill=9), seq=3, stamp=1.5, source=0xABC)
    assert payload[:4] == b"TMW3"
    head_len, seq, stamp, source = struct.unpack_from("<IQdQ", payload, 4)
    assert (seq, stamp, source) == (3, 1.5, 0xABC)
    header = json.loads(payload[PREFIX : PREFIX + head_len])
    assert header["schema"] == "test.Grid" and header["version"] == 2
    assert header["fields"] == {"label": "x", "gain": 1.0}
    body = payload[PREFIX + head_len :]
    assert sum(a["nbytes"] for a in header["arrays"].values()) == len(body)
    meta = header["arrays"]["taxels"]
    taxels = np.frombuffer(body[meta["offset"] : meta["offset"] + meta["nbytes"]], meta["dtype"])
    assert taxels.reshape(meta["shape"]).shape == (12, 4) and set(taxels) == {9}
    pose = header["arrays"]["pose"]
    assert pose["dtype"] == "<f8"
    assert np.frombuffer(body[pose["offset"] :], "<f8").tolist() == [1.0, 2.0, 3.0]


def _frame(head: bytes, body: bytes = b"", seq: int = 1, stamp: float = 1.0, magic: bytes = MAGIC) -> bytes:
    return magic + struct.pack("<IQdQ", len(head), seq, stamp, 0) + head + body


def _tamper(payload: bytes, change, retile: bool = True) -> bytes:  # type: ignore[no-untyped-def]
    """``payload`` with its header changed; with ``retile``, the body is rebuilt to the new sizes (each
    array's bytes cut or zero-filled to its new ``nbytes``, end to end), so only the change is wrong."""
    (head_len,) = struct.unpack_from("<I", payload, 4)
    header = json.loads(payload[PREFIX : PREFIX + head_len])
    body = payload[PREFIX + head_len :]
    old = {name: dict(meta) for name, meta in header["arrays"].items()}
    change(header)
    if retile:
        parts, offset = [], 0
        for name, meta in header["arrays"].items():
            start = old[name]["offset"] if name in old else 0
            part = body[start : start + meta["nbytes"]]
            parts.append(part + bytes(meta["nbytes"] - len(part)))
            meta["offset"] = offset
            offset += meta["nbytes"]
        body = b"".join(parts)
    return _frame(json.dumps(header).encode(), body)


GOOD = encode(grid())


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b"", "truncated"),
        (b"garbage!", "not-a-frame"),
        (GOOD[:-10], "truncated"),
        (GOOD[:20], "truncated"),
        (_frame(b"{nope"), "bad-header"),
        (_frame(b"[]"), "bad-header"),
        (_frame(b"{}", stamp=float("nan")), "bad-header"),
        (_frame(b"{}", magic=b"TMW1"), "not-a-frame"),
        (_frame(b"{}", magic=b"TMW2"), "not-a-frame"),
        (GOOD + b"GARBAGE" * 100, "trailing-bytes"),
        (GOOD + b"\0", "trailing-bytes"),
        (GOOD + GOOD, "trailing-bytes"),
        (GOOD[:-1], "truncated"),
        (GOOD[: PREFIX - 1], "truncated"),
        (_tamper(GOOD, lambda h: h["arrays"]["pose"].update(offset=1201), retile=False), "bad-array"),
        (_tamper(GOOD, lambda h: h["arrays"]["pose"].update(offset=1199), retile=False), "bad-array"),
        (_tamper(GOOD, lambda h: h["arrays"]["pose"].update(offset=0), retile=False), "bad-array"),
        (_tamper(GOOD, lambda h: h["arrays"]["pose"].update(offset=1200.0), retile=False), "bad-array"),
        (_tamper(GOOD, lambda h: h["arrays"]["pose"].update(note="x")), "bad-array"),
        (_tamper(GOOD, lambda h: h.update(note="x")), "bad-header"),
        (_tamper(GOOD, lambda h: h.update(schema="test.Other")), "wrong-schema"),
        (_tamper(GOOD, lambda h: h.update(version=1)), "wrong-version"),
        (_tamper(GOOD, lambda h: h.pop("fields")), "bad-header"),
        (_tamper(GOOD, lambda h: h["arrays"]["taxels"].update(shape=[12, 99])), "bad-array"),
        (_tamper(GOOD, lambda h: h["arrays"]["taxels"].update(dtype="|O")), "bad-array"),
        (
            _tamper(GOOD, lambda h: h["arrays"]["taxels"].update(dtype="<f8", shape=[12, 12], nbytes=1152)),
            "invalid",
        ),
        (
            _tamper(GOOD, lambda h: h["arrays"]["taxels"].update(shape=[11, 100], nbytes=1100)),
            "invalid",
        ),
        (_tamper(GOOD, lambda h: h["arrays"].pop("pose")), "wrong-fields"),
        (_tamper(GOOD, lambda h: h["fields"].update(gain="loud")), "invalid"),
        (_tamper(GOOD, lambda h: h["fields"].update(gain=None)), "invalid"),
        (_tamper(GOOD, lambda h: h["fields"].update(extra=1)), "invalid"),
    ],
)
def test_bad_samples_are_rejected_with_a_reason(payload: bytes, reason: str) -> None:
    with pytest.raises(DecodeError) as info:
        decode(payload, Grid)
    assert info.value.reason == reason


def _padded_header(payload: bytes, before: bytes, after: bytes) -> bytes:
    (head_len,) = struct.unpack_from("<I", payload, 4)
    head = payload[PREFIX : PREFIX + head_len]
    return _frame(before + head + after, payload[PREFIX + head_len :])


@pytest.mark.parametrize(("before", "after"), [(b"", b" "), (b"\n", b""), (b"", b"\0"), (b" ", b"\t")])
def test_bytes_around_the_header_json_are_refused(before: bytes, after: bytes) -> None:
    # JSON parsers skip blanks around a value; a frame must not hide bytes there either.
    with pytest.raises(DecodeError) as info:
        decode(_padded_header(GOOD, before, after), Grid)
    assert info.value.reason == "bad-header"


@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (GOOD + b"x", "trailing-bytes"),
        (GOOD[:-1], "truncated"),
        (_padded_header(GOOD, b"", b" "), "bad-header"),
    ],
)
def test_a_frame_read_without_its_type_is_exact_too(payload: bytes, reason: str) -> None:
    # What tmw echo and the recorder parse: the same checks of sizes as a typed port.
    with pytest.raises(DecodeError) as info:
        decode_frame(payload)
    assert info.value.reason == reason


def test_source_travels_in_the_prefix_and_survives_a_replayed_frame() -> None:
    payload = encode(grid(), seq=7, stamp=2.0, source=2**64 - 1)
    frame = decode_frame(payload)
    assert (frame.seq, frame.source) == (7, 2**64 - 1)
    assert encode_frame(frame) == payload
    assert decode_frame(encode(grid())).source == 0
    with pytest.raises(MessageError, match="source"):
        encode(grid(), source=2**64)


def test_nan_in_an_array_is_rejected_on_decode() -> None:
    msg = grid()
    msg.pose = np.array([0.0, np.nan, 1.0])  # assignment skips validation; the encoder re-checks dtype only
    with pytest.raises(DecodeError) as info:
        decode(encode(msg), Grid)
    assert info.value.reason == "invalid"


def test_nan_in_a_float_field_never_passes() -> None:
    msg = grid()
    msg.gain = float("nan")
    with pytest.raises(DecodeError):
        decode(encode(msg), Grid)


@settings(max_examples=60, deadline=None)
@given(
    taxels=hnp.arrays(np.uint8, st.tuples(st.just(12), st.integers(0, 120))),
    pose=hnp.arrays(np.float64, 3, elements=st.floats(-1e9, 1e9)),
    label=st.text(max_size=40),
    seq=st.integers(0, 2**53),
    stamp=st.floats(0, 2e9),
)
def test_codec_round_trip_property(
    taxels: np.ndarray, pose: np.ndarray, label: str, seq: int, stamp: float
) -> None:
    msg = Grid(taxels=taxels, pose=pose, label=label)
    out = decode(encode(msg, seq=seq, stamp=stamp), Grid)
    assert np.array_equal(out.taxels, taxels) and np.array_equal(out.pose, pose)
    assert out.label == label and out.seq == seq and out.stamp == stamp


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_escape_as_anything_but_decode_error(data: bytes) -> None:
    with contextlib.suppress(DecodeError):
        decode(data, Grid)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(GOOD) - 1), st.integers(0, 255))
def test_flipped_bytes_are_rejected_or_decode_to_a_valid_message(index: int, value: int) -> None:
    corrupted = bytearray(GOOD)
    corrupted[index] = value
    try:
        out = decode(bytes(corrupted), Grid)
    except DecodeError:
        return
    assert out.taxels.shape[0] == 12 and np.isfinite(out.pose).all()


def test_registry_finds_types_and_suggests_close_names() -> None:
    assert message_type("test.Grid") is Grid
    with pytest.raises(RegistryError, match="Did you mean: test.Grid"):
        message_type("test.Gird")


def test_from_jsonable_names_the_bad_field() -> None:
    assert from_jsonable(Grid, {"taxels": [[1] * 3] * 12, "pose": [0, 0, 1]}).taxels.shape == (12, 3)
    with pytest.raises(MessageError, match="pose"):
        from_jsonable(Grid, {"taxels": [[1] * 3] * 12, "pose": [0, 1]})


def test_frame_is_readable_without_knowing_the_type() -> None:
    frame = decode_frame(encode(grid(n=2)))
    assert frame.schema == "test.Grid" and frame.arrays["taxels"].shape == (12, 2)
    assert frame.fields["label"] == "x"


def test_a_steady_layout_decodes_the_same_on_the_cached_path() -> None:
    first = encode(grid(fill=1), seq=1, stamp=1.0)
    again = encode(grid(fill=2), seq=2, stamp=2.0)
    head_len = struct.unpack_from("<I", first, 4)[0]
    assert (
        first[PREFIX : PREFIX + head_len] == again[PREFIX : PREFIX + head_len]
    )  # only seq, stamp and arrays change
    a, b = decode(first, Grid), decode(again, Grid)
    assert (b.seq, b.stamp, b.label, b.gain) == (2, 2.0, "x", 1.0)
    assert set(b.taxels.ravel()) == {2} and set(a.taxels.ravel()) == {1}
    assert a.__pydantic_fields_set__ == b.__pydantic_fields_set__ == set(Grid.model_fields)
    assert list(b.__dict__) == list(Grid.model_fields)
    assert b.model_dump(exclude={"taxels", "pose"}) == {"seq": 2, "stamp": 2.0, "label": "x", "gain": 1.0}
    b.label = "changed"
    assert decode(again, Grid).label == "x"  # messages never share their plain fields


def test_the_cached_path_still_checks_array_values_and_sizes() -> None:
    good = encode(grid(), stamp=1.0)
    decode(good, Grid)
    bad = grid()
    bad.pose = np.array([0.0, np.inf, 0.0])
    with pytest.raises(DecodeError) as info:
        decode(encode(bad), Grid)
    assert info.value.reason == "invalid"
    with pytest.raises(DecodeError) as info:
        decode(good[:-1], Grid)
    assert info.value.reason == "truncated"


def test_equal_but_differently_typed_values_get_their_own_headers() -> None:
    class Flag(Message):
        schema_name = "test.Flag"
        value: bool | int = 0

    assert decode(encode(Flag(value=True)), Flag).value is True
    assert type(decode(encode(Flag(value=1)), Flag).value) is int


def test_types_with_validators_are_validated_in_full_every_time() -> None:
    from pydantic import model_validator

    class Even(Message):
        schema_name = "test.Even"

        @model_validator(mode="after")
        def seq_is_even(self) -> Even:
            if self.seq % 2:
                raise ValueError("odd seq")
            return self

    assert decode(encode(Even(), seq=2), Even).seq == 2
    with pytest.raises(DecodeError) as info:
        decode(encode(Even(), seq=3), Even)  # same header bytes as the frame above
    assert info.value.reason == "invalid"


def test_out_of_range_seq_and_non_finite_stamp_are_refused_when_encoding() -> None:
    with pytest.raises(MessageError, match="seq"):
        encode(grid(), seq=-1)
    with pytest.raises(MessageError, match="stamp"):
        encode(grid(), stamp=float("inf"))


def test_a_frame_of_the_old_wire_format_says_so() -> None:
    with pytest.raises(DecodeError, match="wire format"):
        decode(_frame(b"{}", magic=b"TMW1"), Grid)


def test_the_caches_stay_bounded_in_entries_and_size() -> None:
    from tactile_mw.messages import _CACHE_ENTRIES, _CACHE_HEAD_BYTES

    for i in range(3 * _CACHE_ENTRIES):
        decode(encode(Grid(taxels=np.zeros((12, 1), np.uint8), pose=np.zeros(3), label=str(i))), Grid)
    codec = Grid._codec
    assert 0 < len(codec.heads) <= _CACHE_ENTRIES and 0 < len(codec.layouts) <= _CACHE_ENTRIES
    codec.forget()
    long = Grid(taxels=np.zeros((12, 1), np.uint8), pose=np.zeros(3), label="x" * _CACHE_HEAD_BYTES)
    assert decode(encode(long), Grid).label == long.label
    assert not codec.heads and not codec.layouts


def test_an_arrays_only_type_round_trips_on_the_cached_paths() -> None:
    class Image(Message):
        schema_name = "test.Image"
        pixels: Annotated[np.ndarray, Array("uint8", (None, None))]

    rng = np.random.default_rng(3)
    for shape in [(2, 3), (2, 3), (4, 1), (2, 3), (4, 1)]:
        pixels = rng.integers(0, 256, shape, dtype=np.uint8)
        out = decode(encode(Image(pixels=pixels), seq=5, stamp=2.0), Image)
        assert out.pixels.shape == shape and np.array_equal(out.pixels, pixels) and out.seq == 5
    assert len(Image._codec.heads) == 2 and len(Image._codec.layouts) == 2


def _outcome(payload: bytes, warm: bool) -> object:
    codec = Grid._codec
    codec.forget()
    if warm:
        decode(GOOD, Grid)  # GOOD's header is now known: the cached path takes every frame that shares it
    try:
        msg = decode(payload, Grid)
    except DecodeError as exc:
        return exc.reason
    return (msg.seq, msg.stamp, msg.label, msg.gain, msg.taxels.tobytes(), msg.pose.tobytes())


@settings(max_examples=200, deadline=None)
@given(st.integers(0, len(GOOD) - 1), st.integers(0, 255), st.integers(0, len(GOOD)))
def test_the_cached_path_decides_as_the_full_path_does(index: int, value: int, length: int) -> None:
    corrupted = bytearray(GOOD)
    corrupted[index] = value
    payload = bytes(corrupted)[:length]
    assert _outcome(payload, warm=True) == _outcome(payload, warm=False)
