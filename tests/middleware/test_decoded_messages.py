"""A decoded message is indistinguishable from a validated one.

The decoders (messages._Codec.decode and its compiled twin) build a message of a header seen before from
its checked parts, writing pydantic's instance internals (``__dict__``, ``__pydantic_fields_set__``,
``__pydantic_extra__``, ``__pydantic_private__``) instead of validating again. pyproject.toml bounds
pydantic below 3; these tests fail loudly if a pydantic release in that range keeps more, or other, state
on an instance than what the decoders write."""

from __future__ import annotations

import copy
import pickle
from typing import Annotated, Any

import numpy as np
import pytest

from tactile_mw import messages
from tactile_mw.examples import Tick
from tactile_mw.messages import Array, Message, decoder, encode


class Reading(Message):
    """Plain fields only: such messages compare with ``==`` (arrays do not)."""

    schema_name = "tests.Reading"
    count: int
    value: float
    label: str = "x"
    ok: bool = True


class Frame(Message):
    schema_name = "tests.DecodedFrame"
    pixels: Annotated[np.ndarray, Array("uint8", (2, 3))]
    gain: float = 1.0


def _decoded_twice(msg: Message, monkeypatch: pytest.MonkeyPatch) -> tuple[Any, Any]:
    """The first decoding validates; the second, of the same header, takes the decoder's short cut, which
    must not validate again (else these tests would compare two validated messages and could not fail)."""
    type(msg)._codec.forget()
    frame = encode(msg, seq=7, stamp=123.5, source=9)
    decode = decoder(type(msg))
    first = decode(frame)

    def no_validation(*args: Any) -> None:
        raise AssertionError("the second decoding of a known header validated again")

    with monkeypatch.context() as patched:
        patched.setattr(messages, "_bind", no_validation)
        second = decode(frame)
    return first, second


def _validated(cls: type[Message], decoded: Message) -> Any:
    return cls.model_validate({name: getattr(decoded, name) for name in cls.model_fields})


@pytest.mark.parametrize(
    "msg", [Reading(count=3, value=0.25, label="tap", ok=False), Reading(count=0, value=1.0)]
)
def test_a_decoded_plain_message_equals_a_validated_one(
    hot_path: str, msg: Reading, monkeypatch: pytest.MonkeyPatch
) -> None:
    _, decoded = _decoded_twice(msg, monkeypatch)
    validated = _validated(Reading, decoded)
    assert type(decoded) is Reading
    assert decoded == validated and validated == decoded
    assert decoded.model_dump() == validated.model_dump()
    assert decoded.model_dump_json() == validated.model_dump_json()
    assert decoded.model_fields_set == validated.model_fields_set == set(Reading.model_fields)
    assert decoded.__pydantic_extra__ == validated.__pydantic_extra__
    assert decoded.__pydantic_private__ == validated.__pydantic_private__
    assert repr(decoded) == repr(validated)
    assert list(decoded.__dict__) == list(validated.__dict__)  # field order, as model_dump shows it
    assert decoded.model_copy() == validated
    assert decoded.model_copy(update={"count": 5}) == validated.model_copy(update={"count": 5})
    assert copy.deepcopy(decoded) == validated
    assert pickle.loads(pickle.dumps(decoded)) == validated


def test_a_decoded_message_with_arrays_behaves_as_a_validated_one(
    hot_path: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    for msg in (Frame(pixels=np.arange(6, dtype=np.uint8).reshape(2, 3), gain=0.5),
                Tick(count=4, values=np.array([1.0, -2.5]), label="t")):  # fmt: skip
        _, decoded = _decoded_twice(msg, monkeypatch)
        cls = type(msg)
        validated = _validated(cls, decoded)
        assert type(decoded) is cls
        assert decoded.model_fields_set == validated.model_fields_set == set(cls.model_fields)
        assert list(decoded.__dict__) == list(validated.__dict__)
        for dumped in (
            decoded.model_dump(),
            decoded.model_copy().model_dump(),
            copy.deepcopy(decoded).model_dump(),
        ):
            assert dumped.keys() == validated.model_dump().keys()
            for name, value in validated.model_dump().items():
                np.testing.assert_array_equal(dumped[name], value)
        assert decoded.model_dump_json() == validated.model_dump_json()
        assert repr(decoded) == repr(validated)
