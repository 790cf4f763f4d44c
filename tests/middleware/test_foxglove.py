"""Recordings that Foxglove opens: schemas in the part of JSON Schema its parser reads, checked by our
rules and by Foxglove's own parser (node); samples in the shape the schema states, plottable to every
taxel; heat maps; exact replay of the JSON form; the official mcap reader decodes every channel."""

from __future__ import annotations

import json
import math
import subprocess
import typing
from collections import Counter
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import pytest
from google.protobuf import descriptor_pb2
from mcap.reader import make_reader
from pydantic import BaseModel

from tactile_mw.cli.common import import_message_packages
from tactile_mw.examples import Tick
from tactile_mw.messages import _REGISTRY, Array, Message, decode_frame, encode, encode_frame
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.recording import Recorder, decoder_factory, frame_from_json, frame_to_json, read_messages
from tactile_mw.schemas import foxglove_problems, message_json, plan_for_frame, plan_for_type
from tactile_mw.views import View, _colormap, heat_map, port_channels
from tests.conftest import REPO, Processes, wait_until
from tests.foxglove import parser

import_message_packages()
import tactile_mw.module  # noqa: E402  (its RPC message types register on import)


def project_types() -> list[type[Message]]:
    """Every registered message type of the middleware and of the modules (not those of tests)."""
    assert tactile_mw.module  # the import above is for its types
    return sorted(
        (c for c in _REGISTRY.values() if c.__module__.split(".")[0] in ("tactile_mw", "modules")),
        key=lambda c: c.schema_name,
    )


def sample_of(cls: type[Message]) -> Message:
    """A valid message of ``cls`` with every field set: numbers 1, the first choice of a Literal, arrays
    of 4 per free axis counting up, so every element is distinct."""
    values: dict[str, Any] = {}
    for name, info in cls.model_fields.items():
        if name in ("seq", "stamp"):
            continue
        spec = next((m for m in info.metadata if isinstance(m, Array)), None)
        if spec is not None:
            shape = tuple(4 if s is None else s for s in (spec.shape or (4,)))
            values[name] = (np.arange(math.prod(shape)) % 200).reshape(shape).astype(spec.np_dtype)
            continue
        values[name] = _value_of(info.annotation)
    return cls.model_validate(values)


def _value_of(annotation: Any) -> Any:
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is Literal:
        return args[0]
    if origin in (typing.Union, __import__("types").UnionType):
        return _value_of(next(a for a in args if a is not type(None)))
    if origin is list:
        return [_value_of(args[0])]
    if origin is dict:
        return {"k": _value_of(args[1])}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return {n: _value_of(i.annotation) for n, i in annotation.model_fields.items()}
    return {bool: True, int: 1, float: 1.0, str: "x"}.get(annotation, 1)


def scalar_paths(body: Any, prefix: str = "") -> dict[str, Any]:
    """Every scalar leaf of a JSON message as a Foxglove message path (``taxels[3].values[2]``); nulls are
    left out (an unset optional object has no leaf)."""
    out: dict[str, Any] = {}
    if isinstance(body, dict):
        for key, value in body.items():
            out.update(scalar_paths(value, f"{prefix}.{key}" if prefix else key))
    elif isinstance(body, list):
        for i, value in enumerate(body):
            out.update(scalar_paths(value, f"{prefix}[{i}]"))
    elif body is not None:
        out[prefix] = body
    return out


# ------------------------------------------------------------------------------------- our own rules


@pytest.mark.parametrize("cls", project_types(), ids=lambda c: c.schema_name)
def test_every_message_type_meets_foxglove_schema_rules(cls: type[Message]) -> None:
    plan = plan_for_type(cls)
    assert foxglove_problems(plan.schema) == []
    assert set(plan.schema["properties"]) == {*cls.model_fields, "_tmw"}


def test_the_checker_finds_what_foxglove_refuses() -> None:
    pydantic_form = {
        "type": "object",
        "properties": {
            "taxels": {"type": "array", "x-dtype": "uint8"},
            "to_x_mm": {"anyOf": [{"type": "number"}, {"type": "null"}]},
            "grid": {"type": "array", "items": {"type": "array", "items": {"type": "number"}}},
            "_tmw": {"type": "object", "description": "metadata"},
        },
    }
    assert foxglove_problems(pydantic_form) == [
        "taxels: an array without items",
        "to_x_mm: type None (needs one of boolean, integer, number, string, object, array)",
        "grid[]: array items of type 'array' (scalars or objects only)",
        "_tmw: an object without properties",
    ]


class Pose(BaseModel):
    x: float
    label: Literal["a", "b"] = "a"


class Awkward(Message):
    """Every kind of field pydantic describes in ways Foxglove's parser refuses."""

    schema_name = "test.Awkward"
    pose: Pose
    maybe_pose: Pose | None = None
    poses: list[Pose] = []
    maybe: float | None = None
    number: int | float = 0
    anything: Any = None
    table: dict[str, int] = {}
    grid: list[list[int]] = []
    cube: Annotated[np.ndarray, Array("int16", (2, None, 3))]
    free: Annotated[np.ndarray, Array("float32")]
    noisy: Annotated[np.ndarray, Array("float64", (None,), allow_nonfinite=True)]
    wave: Annotated[np.ndarray, Array("complex128", (None,))]
    flags: Annotated[np.ndarray, Array("bool", (None, None))]


def awkward_frame() -> bytes:
    msg = Awkward(
        pose=Pose(x=1.5),
        poses=[Pose(x=2.0, label="b")],
        maybe=None,
        number=2.5,
        anything={"nested": [1, {"deep": None}]},
        table={"a": 1},
        grid=[[1, 2], [3]],
        cube=np.arange(12, dtype=np.int16).reshape(2, 2, 3),
        free=np.arange(6, dtype=np.float32).reshape(3, 2),
        noisy=np.array([1.0, math.nan, math.inf, -math.inf, 5e-324]),
        wave=np.array([1 + 2j, -0.5j]),
        flags=np.array([[True, False], [False, True]]),
    )
    return encode(msg, seq=7, stamp=1234.5)


def test_awkward_fields_are_written_in_the_shape_their_schema_states() -> None:
    plan = plan_for_type(Awkward)
    assert foxglove_problems(plan.schema) == []
    assert plan.json_fields == {"anything", "table", "grid"}
    properties = plan.schema["properties"]
    assert properties["maybe_pose"]["type"] == "object" and properties["maybe"]["type"] == "number"
    assert properties["poses"]["items"]["properties"]["label"]["type"] == "string"
    assert properties["cube"]["items"]["properties"]["values"]["items"]["properties"]["values"] == {
        "type": "array",
        "items": {"type": "integer"},
    }
    body = message_json(decode_frame(awkward_frame()), plan)
    assert body["cube"][1]["values"][0]["values"] == [6, 7, 8]
    assert body["free"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]  # any rank: flat, shape in _tmw
    assert body["noisy"] == [1.0, None, None, None, 5e-324]
    assert body["wave"] == [1.0, 2.0, -0.0, -0.5]
    assert json.loads(body["anything"]) == {"nested": [1, {"deep": None}]}
    assert body["_tmw"]["arrays"]["free"] == {"dtype": "<f4", "shape": [3, 2]}


def test_the_json_form_rebuilds_the_exact_frame_of_awkward_types() -> None:
    payload = awkward_frame()
    data = frame_to_json(decode_frame(payload))
    json.loads(data, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert encode_frame(frame_from_json(data)) == payload


def test_recordings_made_before_keep_replaying() -> None:
    old = (
        b'{"seq":3,"stamp":2.0,"count":1,"label":"","values":[[1.0,2.0],[3.0,4.0]],'
        b'"_tmw":{"schema":"tmw.Tick","version":1,"arrays":{"values":{"dtype":"<f8","shape":[2,2]}}}}'
    )
    frame = frame_from_json(old)
    assert frame.arrays["values"].tolist() == [[1.0, 2.0], [3.0, 4.0]] and frame.seq == 3


def test_a_type_unknown_here_gets_a_schema_from_its_sample() -> None:
    from tactile_mw.messages import Frame

    frame = Frame(
        "elsewhere.Thing",
        2,
        1,
        5.0,
        {"n": 3, "name": "a", "ratios": [0.5, 1], "extra": {"a": 1}, "gone": None},
        {"grid": np.ones((2, 3), dtype=np.uint16)},
    )
    plan = plan_for_frame(frame)
    assert foxglove_problems(plan.schema) == []
    assert plan.schema["properties"]["ratios"] == {"type": "array", "items": {"type": "number"}}
    assert plan.json_fields == {"extra", "gone"}
    again = frame_from_json(frame_to_json(frame))
    assert again.fields == frame.fields and again.arrays["grid"].shape == (2, 3)


# ------------------------------------------------------------------------------ Foxglove's own parser


@pytest.fixture(scope="module")
def foxglove_parser() -> Path:
    try:
        return parser.install()
    except RuntimeError as exc:
        pytest.fail(str(exc))


@pytest.mark.timeout(900)
def test_foxglove_parses_every_schema_and_plots_every_scalar(foxglove_parser: Path, tmp_path: Path) -> None:
    requests = []
    expected: dict[str, dict[str, Any]] = {}
    for cls in [*project_types(), Awkward]:
        frame = decode_frame(awkward_frame() if cls is Awkward else encode(sample_of(cls), seq=2, stamp=9.5))
        (own, *_views) = port_channels(f"/{cls.schema_name}", frame)
        text = own.encode(frame).decode()
        paths = scalar_paths(json.loads(text))
        expected[own.topic] = paths
        requests.append(
            {
                "topic": own.topic,
                "schemaName": own.schema_name,
                "schemaEncoding": own.schema_encoding,
                "schemaData": own.schema_data.decode(),
                "messageEncoding": own.message_encoding,
                "messages": [text],
                "paths": list(paths),
            }
        )
    # What recordings held before: Foxglove refuses it, so the parser run can fail.
    requests.append({**requests[0], "topic": "/old", "schemaData": json.dumps({"type": "object"})})
    results = {r["topic"]: r for r in parser.parse_channels(foxglove_parser, requests, tmp_path)}
    old = results.pop("/old")
    assert not old["ok"], "Foxglove's parser took an object schema without properties"
    assert set(results) == set(expected)
    for topic, result in results.items():
        assert result["ok"], f"{topic}: Foxglove refuses the schema: {result['error']}"
        for path, value in expected[topic].items():
            resolved = result["paths"][path]
            assert resolved["ok"], f"{topic}: {resolved['error']}"
            assert resolved["value"] == value, f"{topic} {path}"
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                assert resolved["type"] == "float64", f"{topic} {path} is not plottable"
    taps = results["/tactile.Tap"]["paths"]
    assert taps["taxels[3].values[2]"] == {"ok": True, "type": "float64", "value": 14}


# ------------------------------------------------------------------------------------------- heat map


def decode_raw_image(schema_data: bytes, data: bytes) -> Any:
    from google.protobuf import descriptor_pool, message_factory

    files = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
    pool = descriptor_pool.DescriptorPool()
    for file in files.file:
        pool.Add(file)
    image_type = message_factory.GetMessageClass(pool.FindMessageTypeByName("foxglove.RawImage"))
    return image_type.FromString(data)


def test_a_tap_has_a_heat_map_of_its_taxels() -> None:
    from modules.messages import Tap

    taxels = np.zeros((12, 100), dtype=np.uint8)
    taxels[3, 10] = 255
    taxels[11, 99] = 128
    frame = decode_frame(
        encode(Tap(taxels=taxels, x_mm=0, y_mm=0, contact=True, max_pressure=255), stamp=3.25)
    )
    _, view = port_channels("/tactile_sensor/taps", frame)
    assert (view.topic, view.schema_name, view.schema_encoding) == (
        "/tactile_sensor/taps/heatmap",
        "foxglove.RawImage",
        "protobuf",
    )
    image = decode_raw_image(view.schema_data, view.encode(frame))
    assert (image.width, image.height, image.encoding, image.step) == (100, 12 * 8, "rgb8", 300)
    assert image.timestamp.seconds == 3 and image.timestamp.nanos == 250_000_000
    pixels = np.frombuffer(image.data, dtype=np.uint8).reshape(96, 100, 3)
    lut = _colormap("inferno")
    assert (pixels[3 * 8 : 4 * 8, 10] == lut[255]).all()  # the hot taxel's band, full scale
    assert (pixels[11 * 8 + 7, 99] == lut[128]).all()
    assert (pixels[0, 0] == lut[0]).all()


def test_types_without_views_have_only_their_own_channel() -> None:
    from tactile_mw.examples import Tick

    frame = decode_frame(encode(Tick(count=1, values=[1.0])))
    assert [c.topic for c in port_channels("/ticker/ticks", frame)] == ["/ticker/ticks"]


# ----------------------------------------------------------------------------------- a recorded run


@pytest.fixture(scope="module")
def recorded_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.modules.apps import running_app

    out = tmp_path_factory.mktemp("run")
    recording = out / "run.mcap"
    app = REPO / "configs" / "contour_following.yaml"
    with running_app(app, out / "out", "params.max_steps=2", record=recording) as run:
        assert run.wait(timeout=180) == 0, run.log[-4000:]
    return recording


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_a_recorded_run_opens_in_foxglove(recorded_run: Path, foxglove_parser: Path, tmp_path: Path) -> None:
    with recorded_run.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        first: dict[int, bytes] = {}
        for _, channel, message in reader.iter_messages():
            first.setdefault(channel.id, message.data)
    channels = summary.channels
    topics = {c.topic for c in channels.values()}
    assert {
        "/tactile_sensor/taps",
        "/tactile_sensor/taps/heatmap",
        "/sim_world/skin/heatmap",
        "/motor_command/state",
    } <= topics
    requests = []
    for channel in channels.values():
        schema = summary.schemas[channel.schema_id]
        if schema.encoding != "jsonschema":
            assert (schema.name, channel.message_encoding) == ("foxglove.RawImage", "protobuf")
            continue
        assert foxglove_problems(json.loads(schema.data)) == [], channel.topic
        requests.append(
            {
                "topic": channel.topic,
                "schemaName": schema.name,
                "schemaEncoding": schema.encoding,
                "schemaData": schema.data.decode(),
                "messageEncoding": channel.message_encoding,
                "messages": [first[channel.id].decode()] if channel.id in first else [],
                "paths": ["taxels[11].values[0]", "x_mm"] if channel.topic == "/tactile_sensor/taps" else [],
            }
        )
    results = parser.parse_channels(foxglove_parser, requests, tmp_path)
    refused = {r["topic"]: r["error"] for r in results if not r["ok"]}
    assert refused == {}
    (taps,) = [r for r in results if r["topic"] == "/tactile_sensor/taps"]
    assert all(p["ok"] and p["type"] == "float64" for p in taps["paths"].values()), taps["paths"]


@pytest.mark.slow
def test_the_mcap_reader_decodes_every_channel_of_a_run(recorded_run: Path) -> None:
    decoded: dict[str, int] = {}
    with recorded_run.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[decoder_factory()])
        summary = reader.get_summary()
        assert summary is not None
        for _, channel, _, message in reader.iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
            if channel.topic == "/tactile_sensor/taps":
                assert len(message["taxels"]) == 12 and len(message["taxels"][0]["values"]) > 0
            if channel.topic == "/tactile_sensor/taps/heatmap":
                assert message.encoding == "rgb8" and message.height == 96
    assert set(decoded) == {c.topic for c in summary.channels.values()}
    assert summary.statistics is not None
    assert sum(decoded.values()) == summary.statistics.message_count


@pytest.mark.slow
def test_a_launched_recording_holds_the_app_its_parameters_and_the_build(recorded_run: Path) -> None:
    with recorded_run.open("rb") as stream:
        records = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert set(records) >= {"tactile-mw", "application", "parameters"}
    app = REPO / "configs" / "contour_following.yaml"
    assert records["application"]["text"] == app.read_text()
    assert records["application"]["file"] == str(app)
    assert "params.max_steps=2" in json.loads(records["application"]["overrides"])
    assert json.loads(records["parameters"]["max_steps"]) == 2  # after --set
    assert records["parameters"]["mode"] == "active"
    build = records["tactile-mw"]
    assert build["version"] == tactile_mw.__version__
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    )
    assert build["git_revision"].removesuffix("-dirty") == head.stdout.strip()


def test_tmw_record_writes_its_build_and_the_records_it_is_given(
    processes: Processes, network: NetworkConfig, tmp_path: Path
) -> None:
    extra = tmp_path / "meta.json"
    extra.write_text(json.dumps({"run": {"operator": "ann", "trial": 3}}))
    out = tmp_path / "ticks.mcap"
    recorder = processes.tmw("record", str(out), "/ticker/ticks", "-n", "3", "-q", "--metadata", str(extra))
    with Node("ticker", network) as node:
        pub = node.publisher("/ticker/ticks", Tick)
        assert wait_until(lambda: pub.has_subscribers, 20.0)
        for i in range(3):
            pub.publish(Tick(count=i, values=[float(i)]))
        assert recorder.wait(timeout=30) == 0
    with out.open("rb") as stream:
        records = {m.name: m.metadata for m in make_reader(stream).iter_metadata()}
    assert records["run"] == {"operator": "ann", "trial": "3"}
    assert records["tactile-mw"]["version"] == tactile_mw.__version__
    assert "record" in records["tactile-mw"]["command"]


def test_a_metadata_file_that_is_not_records_is_one_clear_error(processes: Processes, tmp_path: Path) -> None:
    bad = tmp_path / "meta.json"
    bad.write_text(json.dumps({"operator": "ann"}))
    done = processes.run_tool("record", str(tmp_path / "x.mcap"), "--metadata", str(bad))
    assert done.returncode == 1
    assert done.stderr.strip().splitlines() == [
        f'error: --metadata {bad}: needs a JSON object of records, e.g. {{"run": {{"key": "v"}}}}'
    ]
    assert not (tmp_path / "x.mcap").exists()


class Patch(Message):
    """A type whose heat-map view cannot render the 1-D samples its free-rank array allows."""

    schema_name = "test.Patch"
    grid: Annotated[np.ndarray, Array("uint8")]

    @classmethod
    def foxglove_views(cls) -> list[View]:
        return [heat_map("grid")]


def test_a_view_that_cannot_render_a_sample_leaves_the_port_recorded(
    network: NetworkConfig, tmp_path: Path
) -> None:
    out = tmp_path / "patch.mcap"
    with Node("patcher", network) as node:
        recorder = Recorder(node, out, ["/patcher/grid"])
        pub = node.publisher("/patcher/grid", Patch)
        assert wait_until(lambda: pub.has_subscribers, 10.0)
        pub.publish(Patch(grid=np.ones((2, 3), dtype=np.uint8)))
        pub.publish(Patch(grid=np.ones(4, dtype=np.uint8)))  # 1-D: no heat map
        assert wait_until(lambda: recorder.stats.messages == 2, 10.0)
        recorder.close()
    assert recorder.stats.view_errors == 1 and recorder.stats.rejected == 0
    with out.open("rb") as stream:
        per_topic = Counter(c.topic for _, c, _ in make_reader(stream).iter_messages())
    assert per_topic == {"/patcher/grid": 2, "/patcher/grid/heatmap": 1}
    assert [r.frame.arrays["grid"].shape for r in read_messages(out)] == [(2, 3), (4,)]
