"""The bridge's mapping and conversions, in pure Python (no YARP needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from modules.messages import MotorState, SkinTap
from tactile_mw.bridge.mapping import load_mapping
from tactile_mw.errors import ConfigError, MessageError
from tactile_mw.examples import Tick


def link(**fields: Any) -> dict[str, Any]:
    return {
        "yarp": "/b/ticks:o",
        "direction": "to_yarp",
        "tmw": "/ticker/ticks",
        "type": "tmw.Tick",
        "fields": ["count", "values"],
        **fields,
    }


def test_a_bottle_carries_one_element_per_field_both_ways() -> None:
    (out,) = load_mapping({"links": [link(fields=["count", "values", "label"])]}).links
    tick = Tick(count=3, values=np.array([1.5, 2.5]), label="hi")
    assert out.to_values(tick) == [3, [1.5, 2.5], "hi"]
    (back,) = load_mapping(
        {"links": [link(direction="from_yarp", fields=["count", "values", "label"])]}
    ).links
    again = back.from_values([3, [1.5, 2.5], "hi"])
    assert (
        isinstance(again, Tick)
        and again.count == 3
        and again.values.tolist() == [1.5, 2.5]
        and again.label == "hi"
    )


def test_a_vector_carries_scalars_then_the_last_array_field() -> None:
    (back,) = load_mapping(
        {"links": [link(direction="from_yarp", carrier="vector", fixed={"label": "y"})]}
    ).links
    tick = back.from_values([7.0, 0.5, 0.25, 0.125])
    assert isinstance(tick, Tick) and (tick.count, tick.values.tolist(), tick.label) == (
        7,
        [0.5, 0.25, 0.125],
        "y",
    )
    (out,) = load_mapping({"links": [link(carrier="vector")]}).links
    assert out.to_values(Tick(count=2, values=np.array([1.0]))) == [2.0, 1.0]


def test_shapes_and_fixed_make_a_typed_message_of_flat_values() -> None:
    mapping = {
        "links": [
            {
                "yarp": "/b/skin:i",
                "direction": "from_yarp",
                "tmw": "/skin/taps",
                "type": "tactile.SkinTap",
                "carrier": "vector",
                "fields": ["taxels"],
                "shapes": {"taxels": [2, -1]},
                "fixed": {"command_id": 4},
            }
        ]
    }
    (back,) = load_mapping(mapping).links
    tap = back.from_values([1, 2, 3, 4, 5, 6])
    assert isinstance(tap, SkinTap) and tap.taxels.tolist() == [[1, 2, 3], [4, 5, 6]] and tap.command_id == 4


def test_a_message_that_does_not_fit_is_a_message_error_saying_why() -> None:
    (back,) = load_mapping({"links": [link(direction="from_yarp")]}).links
    with pytest.raises(MessageError, match=r"a bottle of 1 values, the mapping needs 2 \(count values\)"):
        back.from_values([1])
    with pytest.raises(MessageError, match="count"):
        back.from_values(["one", [1.0]])
    (state,) = load_mapping(
        {
            "links": [
                {
                    "yarp": "/b/s:i",
                    "direction": "from_yarp",
                    "tmw": "/m/state",
                    "type": "motor.State",
                    "fields": ["command_id", "status", "x_mm", "y_mm"],
                }
            ]
        }
    ).links
    assert isinstance(state.from_values([2, "tapped", 1.0, 2.0]), MotorState)
    with pytest.raises(MessageError, match="status"):
        state.from_values([2, "flying", 1.0, 2.0])


@pytest.mark.parametrize(
    ("mapping", "message"),
    [
        (
            {"links": [link(type="tmw.Tock")]},
            r"mapping.links.0.type: message type 'tmw.Tock' is not known.*tmw.Tick",
        ),
        ({"links": [link(fields=["count", "valeus"])]}, r"mapping.links.0: tmw.Tick has no field 'valeus'"),
        (
            {"links": [link(direction="from_yarp", fields=["values"])]},
            r"tmw.Tick needs count; add them to fields or fixed",
        ),
        (
            {"links": [link(carrier="vector", fields=["values", "count"])]},
            "only the last field may be an array",
        ),
        ({"links": [link(carrier="vector", fields=["count", "label"])]}, "'label' is not numeric"),
        ({"links": [link(yarp="ticks")]}, "must start with /"),
        ({"links": [link(), link()]}, "each link needs a YARP port of its own"),
        ({"links": [link(direction="sideways")]}, r"mapping.links.0.direction"),
        ({"links": [link(colour="red")]}, r"mapping.links.0.colour: unknown setting"),
    ],
)
def test_a_bad_mapping_fails_at_load_naming_the_field(mapping: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        load_mapping(mapping)


def test_a_mapping_file_loads(tmp_path: Path) -> None:
    path = tmp_path / "bridge.yaml"
    path.write_text(
        "name: b\nlinks:\n  - {yarp: /b/t:o, direction: to_yarp, tmw: /t/ticks, type: tmw.Tick, fields: [count]}\n"
    )
    assert load_mapping(path).links[0].fields == ["count"]
