"""Plain fields that change from message to message (a command id, a reading): the codec writes and
parses only the fields' JSON and takes the arrays' part of the header from its caches. Frames must be the
bytes the full path writes, and every frame must be decided as the full path decides it."""

from __future__ import annotations

import itertools
import json
import struct
from typing import Annotated, Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import Field

from tactile_mw.errors import DecodeError
from tactile_mw.messages import _CACHE_ENTRIES, _PREFIX, Array, Message, decode, encode
from tactile_mw.messages import _header_json as header_json


class Reading(Message):
    schema_name = "test.Reading"
    taxels: Annotated[np.ndarray, Array("uint8", (12, None))]
    force: Annotated[np.ndarray, Array("float32", (3,))]
    command_id: int = Field(default=0, ge=0)
    gain: float = 1.0
    label: str = ""
    contact: bool = False
    depth_mm: float | None = None


def reading(**fields: Any) -> Reading:
    return Reading(
        taxels=np.full((12, 4), 9, np.uint8), force=np.array([1.0, 2.0, 3.0], np.float32), **fields
    )


def full_path_frame(msg: Reading, seq: int, stamp: float) -> bytes:
    """The frame as the full path writes it, with no cache of any kind."""
    values = msg.__dict__
    fields = {name: values[name] for name in Reading._codec.plain}
    arrays = {name: values[name] for name in Reading._codec.array_names}
    head, blobs = header_json(Reading.schema_name, Reading.schema_version, fields, arrays)
    return b"".join([b"TMW3", struct.pack("<IQdQ", len(head), seq, stamp, 0), head, *blobs])


scalars = st.one_of(
    st.integers(-5, 2**40),
    st.floats(allow_nan=False, allow_infinity=False, width=64),
    st.text(max_size=12),
    st.booleans(),
    st.none(),
)
field_values = st.fixed_dictionaries(
    {
        "command_id": st.integers(0, 2**40),
        "gain": st.floats(allow_nan=False, allow_infinity=False),
        "label": st.text(max_size=20),
        "contact": st.booleans(),
        "depth_mm": st.none() | st.floats(-10, 10),
    }
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field_values)
def test_frames_are_the_full_paths_bytes_and_decode_to_the_same_values(
    hot_path: str, values: dict[str, Any]
) -> None:
    encode(reading(command_id=1), seq=1, stamp=1.0)  # teaches the arrays' part of the header
    msg = reading(**values)
    frame = encode(msg, seq=3, stamp=2.5)
    assert frame == full_path_frame(msg, 3, 2.5)
    out = decode(frame, Reading)
    assert {k: getattr(out, k) for k in values} == values
    assert out.seq == 3 and out.stamp == 2.5 and np.array_equal(out.force, msg.force)


def _with_fields(fields_json: bytes) -> bytes:
    """A frame of a known arrays layout whose header carries ``fields_json`` as its fields."""
    good = encode(reading(command_id=5, label="x"), seq=2, stamp=1.0)
    (head_len,) = struct.unpack_from("<I", good, 4)
    head = good[_PREFIX : _PREFIX + head_len]
    start = head.index(b'"fields":') + len(b'"fields":')
    cut = head.rindex(b',"arrays":')
    new_head = head[:start] + fields_json + head[cut:]
    return (
        good[:4] + struct.pack("<I", len(new_head)) + good[8:_PREFIX] + new_head + good[_PREFIX + head_len :]
    )


def _outcome(frame: bytes, warm: bool) -> object:
    Reading._codec.forget()
    if warm:
        decode(encode(reading(command_id=77), seq=1, stamp=1.0), Reading)  # the arrays' layout is known
    try:
        msg = decode(frame, Reading)
    except DecodeError as exc:
        return exc.reason, str(exc)
    return sorted((k, repr(v)) for k, v in msg.__dict__.items() if k not in ("taxels", "force"))


fields_texts = st.one_of(
    st.dictionaries(
        st.sampled_from(["command_id", "gain", "label", "contact", "depth_mm", "seq", "taxels", "other"]),
        scalars,
        max_size=6,
    ).map(lambda d: json.dumps(d).encode()),
    st.sampled_from(
        [
            b'{"command_id":-1}',  # out of its range
            b'{"command_id":1},"extra":2',  # a second key after the fields
            b'{"command_id":1}{}',
            b"[1,2]",
            b'{"gain":NaN}',
            b'{"label":"a,\\"arrays\\":{}"}',  # the cut's bytes inside a string
            b'{"command_id":1} ',
            b"",
            b'{"arrays":{}}',
        ]
    ),
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(fields_texts)
def test_any_fields_are_decided_as_the_full_path_decides_them(hot_path: str, fields_json: bytes) -> None:
    frame = _with_fields(fields_json)
    assert _outcome(frame, warm=True) == _outcome(frame, warm=False)


def test_a_field_out_of_range_is_refused_with_its_name(hot_path: str) -> None:
    decode(encode(reading(command_id=3)), Reading)
    with pytest.raises(DecodeError, match="command_id") as info:
        decode(_with_fields(b'{"command_id":-1}'), Reading)
    assert info.value.reason == "invalid"


def test_a_cut_or_padded_frame_of_new_fields_is_refused_for_its_reason(hot_path: str) -> None:
    decode(encode(reading(command_id=3)), Reading)
    frame = encode(reading(command_id=4))
    for damaged, reason in ((frame[:-1], "truncated"), (frame + b"\0", "trailing-bytes")):
        with pytest.raises(DecodeError) as info:
            decode(damaged, Reading)
        assert info.value.reason == reason


def test_ever_new_values_keep_every_cache_bounded(hot_path: str) -> None:
    codec = Reading._codec
    codec.forget()
    for command_id in itertools.islice(itertools.count(), 3 * _CACHE_ENTRIES):
        out = decode(encode(reading(command_id=command_id, label=str(command_id))), Reading)
        assert out.command_id == command_id and out.label == str(command_id)
    for cache in (codec.heads, codec.layouts, codec.shapes, codec.array_tails):
        assert 0 < len(cache) <= _CACHE_ENTRIES
    assert len(codec.shapes) == 1 and len(codec.array_tails) == 1  # one arrays layout throughout


def test_new_values_take_the_short_path_after_the_first_message(
    hot_path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Only the first message of an arrays layout is written and parsed in full."""
    from tactile_mw import messages

    codec = Reading._codec
    codec.forget()
    full: list[str] = []

    def counted(what: str, real: Any) -> Any:
        def call(*args: Any) -> Any:
            full.append(what)
            return real(*args)

        return call

    monkeypatch.setattr(messages, "_header_json", counted("write", messages._header_json))
    monkeypatch.setattr(codec, "_decode_full", counted("parse", codec._decode_full))
    for command_id in range(20):
        assert decode(encode(reading(command_id=command_id)), Reading).command_id == command_id
    assert full == ["write", "parse"]
