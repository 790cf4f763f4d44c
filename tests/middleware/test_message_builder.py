"""Building a message from keyword arguments: compiled, values pydantic would keep as they are skip its
validator (``_fast.Builder``); every other call is pydantic's. Whatever the values, a message built either
way must be the same message, and a refusal the same refusal."""

from __future__ import annotations

import enum
from typing import Annotated, Any, Literal

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from tactile_mw import messages
from tactile_mw.messages import Array, Message, encode

pytestmark = pytest.mark.skipif(messages.COMPILED is None, reason="tactile_mw._fast is not built")


class Mode(enum.IntEnum):
    ONE = 1


class Fraction(float):
    pass


class Everything(Message):
    """One field of every kind a builder checks."""

    schema_name = "test.Everything"
    taxels: Annotated[np.ndarray, Array("uint8", (12, None))]
    force: Annotated[np.ndarray, Array("float32", (3,))]
    command_id: int = Field(default=0, ge=0)
    window: int = Field(default=5, gt=0, le=10)
    gain: float = Field(default=1.0, gt=0, lt=2.5)
    depth_mm: float | None = None
    label: str = ""
    kind: Literal["tap", "press"] = "tap"
    contact: bool
    note: str | None = "x"


ARRAYS = {
    "taxels": [
        np.zeros((12, 4), np.uint8),
        np.zeros((12, 0), np.uint8),
        np.zeros((12, 4), np.int16),
        np.zeros((11, 4), np.uint8),
        np.zeros((12, 8), np.uint8)[:, ::2],
        [[0] * 4] * 12,
        np.zeros((12, 4), np.uint8).view(np.ndarray).astype(">u1"),
        5,
    ],
    "force": [
        np.array([1.0, 2.0, 3.0], np.float32),
        np.array([1.0, np.nan, 3.0], np.float32),
        np.array([1.0, 2.0, np.inf], np.float32),
        np.array([1.0, 2.0, 3.0], np.float64),
        np.array([1.0, 2.0, 3.0], ">f4"),
        np.zeros((4,), np.float32),
        [1.0, 2.0, 3.0],
    ],
}
NUMBERS = [0, 1, -1, 3, 10, 11, 2**70, 0.0, -0.0, 1.5, 2.5, 3.0, float("nan"), float("inf"), True, False]
ODD = [
    None,
    "1",
    "tap",
    "press",
    "",
    "x",
    b"1",
    np.int64(2),
    np.float64(1.5),
    Mode.ONE,
    Fraction(1.5),
    [1],
    {},
]
VALUES: dict[str, list[Any]] = {
    **ARRAYS,
    **{name: NUMBERS + ODD for name in ("command_id", "window", "gain", "depth_mm")},
    **{name: [*ODD, 1, 0, True] for name in ("label", "kind", "note")},
    "contact": [True, False, 0, 1, 2, "true", None, np.bool_(True)],
}

#: Values each field keeps as they are (so that a message of only these takes the builder).
KEPT: dict[str, list[Any]] = {
    "taxels": [np.zeros((12, 4), np.uint8), np.zeros((12, 0), np.uint8)],
    "force": [np.array([1.0, 2.0, 3.0], np.float32)],
    "command_id": [0, 3, 2**70],
    "window": [1, 10],
    "gain": [0.5, 2.4],
    "depth_mm": [None, 1.5, -0.0],
    "label": ["", "x"],
    "kind": ["tap", "press"],
    "contact": [True, False],
    "note": [None, "x"],
}
OTHERS = [("unknown", 1), ("seq", 0), ("seq", 7), ("seq", -1), ("seq", 1.0), ("stamp", 0.0), ("stamp", 2)]
REQUIRED = ("taxels", "force", "contact")

# A message of kept values, with up to two of them swapped for any value and maybe one left out: most
# examples sit next to the line between what the builder takes and what it leaves to pydantic.
data_dicts = st.builds(
    lambda kept, optional, swapped, dropped: (
        {
            **{name: kept[name] for name in REQUIRED},
            **{name: kept[name] for name in optional},
            **dict(swapped),
        }
        if dropped is None
        else {
            name: value
            for name, value in {**kept, **dict(swapped)}.items()
            if name != dropped and (name in REQUIRED or name in optional or name not in KEPT)
        }
    ),
    st.fixed_dictionaries({name: st.sampled_from(values) for name, values in KEPT.items()}),
    st.sets(st.sampled_from([name for name in KEPT if name not in REQUIRED])),
    st.lists(
        st.sampled_from([(name, value) for name, values in VALUES.items() for value in values])
        | st.sampled_from(OTHERS),
        max_size=2,
    ),
    st.none() | st.sampled_from(list(KEPT)),
)


def outcome(build: Any) -> tuple[str, Any]:
    try:
        return "built", build()
    except ValidationError as exc:
        return "refused", [(error["type"], error["loc"]) for error in exc.errors()]


def same_message(a: Message, b: Message) -> None:
    assert type(a) is type(b)
    assert a.__dict__.keys() == b.__dict__.keys()
    for name, value in a.__dict__.items():
        other = b.__dict__[name]
        assert type(value) is type(other), name
        if isinstance(value, np.ndarray):
            assert value is other or (value.dtype == other.dtype and np.array_equal(value, other)), name
        else:
            assert value == other, name
    assert a.model_fields_set == b.model_fields_set
    assert a.__pydantic_extra__ == b.__pydantic_extra__
    assert a.__pydantic_private__ == b.__pydantic_private__


def test_the_types_of_the_project_that_can_be_built_get_a_builder() -> None:
    assert Everything._build is not None
    # model_validate, the reference below, is pydantic's validator alone: it never calls __init__.
    assert Everything.__pydantic_custom_init__ is False
    from modules.messages import SkinTap, Tap

    assert SkinTap._build is not None and Tap._build is not None


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data_dicts)
def test_a_message_built_either_way_is_the_same_message(data: dict[str, Any]) -> None:
    fast = outcome(lambda: Everything(**data))
    full = outcome(lambda: Everything.model_validate(data))
    assert fast[0] == full[0], (fast, full)
    if fast[0] == "refused":
        assert fast[1] == full[1]
    else:
        same_message(fast[1], full[1])


def test_values_pydantic_keeps_take_the_builder_and_the_others_do_not() -> None:
    kept = {"taxels": np.zeros((12, 4), np.uint8), "force": np.ones(3, np.float32), "contact": False}
    fresh = Everything.__new__(Everything)
    assert Everything._build(fresh, dict(kept)) is True
    same_message(fresh, Everything.model_validate(kept))
    # Kept by the builder: the very array objects, as pydantic keeps them.
    assert fresh.taxels is kept["taxels"]
    for name, value in [
        ("command_id", -1),  # out of bounds
        ("gain", 2),  # an int for a float field: pydantic converts it
        ("gain", float("nan")),
        ("window", True),  # a bool for an int field
        ("kind", "slide"),  # not one of the literals
        ("label", Fraction(1)),
        ("force", np.ones(3)),  # float64: converted
        ("unknown", 1),
    ]:
        untouched = Everything.__new__(Everything)
        assert Everything._build(untouched, {**kept, name: value}) is False, name
        assert not untouched.__dict__, name
    missing = Everything.__new__(Everything)
    assert Everything._build(missing, {"taxels": kept["taxels"], "force": kept["force"]}) is False


def test_a_message_from_the_builder_encodes_to_the_same_frame() -> None:
    data = {"taxels": np.arange(48, dtype=np.uint8).reshape(12, 4), "force": np.ones(3, np.float32)}
    data |= {"contact": True, "command_id": 7, "gain": 0.5, "kind": "press", "depth_mm": 1.25}
    built = Everything(**data)
    assert encode(built, seq=3, stamp=1.0) == encode(Everything.model_validate(data), seq=3, stamp=1.0)


class Base(Message):
    schema_name = "test.BuilderBase"
    count: int = 0


class WithFieldValidator(Base):
    schema_name = "test.WithFieldValidator"

    @field_validator("count")
    @classmethod
    def _double(cls, value: int) -> int:
        return value * 2


class WithModelValidator(Base):
    schema_name = "test.WithModelValidator"

    @model_validator(mode="after")
    def _check(self) -> WithModelValidator:
        return self


class WithPostInit(Base):
    schema_name = "test.WithPostInit"

    def model_post_init(self, context: Any, /) -> None:
        self.__dict__["count"] = 99


class WithPrivate(Base):
    schema_name = "test.WithPrivate"
    _secret: int = PrivateAttr(default=3)


class WithAlias(Message):
    schema_name = "test.WithAlias"
    count: int = Field(default=0, alias="n")


class WithFactory(Message):
    schema_name = "test.WithFactory"
    count: int = Field(default_factory=lambda: 4)


class WithMultiple(Message):
    schema_name = "test.WithMultiple"
    count: int = Field(default=0, multiple_of=2)


class WithList(Message):
    schema_name = "test.WithList"
    names: list[str] = []


class WithUnion(Message):
    schema_name = "test.WithUnion"
    value: int | str = 0


class WithIntLiteral(Message):
    schema_name = "test.WithIntLiteral"
    value: Literal[1, 2] = 1


class WithStripping(Message):
    schema_name = "test.WithStripping"
    model_config = ConfigDict(str_strip_whitespace=True)
    label: str = ""


class WithValidatedDefault(Message):
    schema_name = "test.WithValidatedDefault"
    gain: float = Field(default=1, validate_default=True)


class WithFloatBoundBeyondDoubles(Message):
    schema_name = "test.WithFloatBoundBeyondDoubles"
    gain: float = Field(default=0.0, lt=2**60 + 1)


class WithNested(Message):
    schema_name = "test.WithNested"
    inner: Base = Base()


@pytest.mark.parametrize(
    ("cls", "data"),
    [
        (WithFieldValidator, {"count": 2}),
        (WithModelValidator, {"count": 2}),
        (WithPostInit, {"count": 2}),
        (WithPrivate, {"count": 2}),
        (WithAlias, {"n": 2}),
        (WithFactory, {}),
        (WithMultiple, {"count": 3}),
        (WithList, {"names": ["a"]}),
        (WithUnion, {"value": "a"}),
        (WithIntLiteral, {"value": 2}),
        (WithStripping, {"label": " a "}),
        (WithValidatedDefault, {}),
        (WithFloatBoundBeyondDoubles, {"gain": 3.0}),
        (WithNested, {"inner": Base(count=1)}),
    ],
)
def test_types_whose_validation_can_change_or_relate_values_are_always_built_by_pydantic(
    cls: type[Message], data: dict[str, Any]
) -> None:
    assert cls._build is None
    built, validated = outcome(lambda: cls(**data)), outcome(lambda: cls.model_validate(data))
    assert built[0] == validated[0]
    if built[0] == "built":
        same_message(built[1], validated[1])
    else:
        assert built[1] == validated[1]


def test_the_parent_keeps_its_builder_when_a_subclass_adds_a_validator() -> None:
    assert Base._build is not None and WithFieldValidator._build is None
    assert WithFieldValidator(count=2).count == 4
    assert Base(count=2).count == 2


def test_without_the_compiled_path_pydantic_builds_every_message(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(messages, "COMPILED", None)

    class Plain(Message):
        schema_name = "test.BuilderPlain"
        count: int = 0

    assert Plain._build is None
    assert Plain(count=3).count == 3
