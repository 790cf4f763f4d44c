"""`tmw foxglove`: ports served live over the Foxglove WebSocket protocol, heat maps too; SIGINT ends it."""

from __future__ import annotations

import base64
import json
import signal
import socket
import struct
import time
from typing import Any

import numpy as np
from websockets.sync.client import ClientConnection, connect

from modules.messages import Tap
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tests.conftest import Processes, free_port, wait_until
from tests.middleware.test_foxglove import decode_raw_image

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01


def listening(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def advertised(ws: ClientConnection, topics: set[str], timeout: float) -> dict[str, dict[str, Any]]:
    """Read control messages until every topic in ``topics`` is advertised; channels by topic."""
    channels: dict[str, dict[str, Any]] = {}
    deadline = time.monotonic() + timeout
    while not topics <= channels.keys():
        remaining = deadline - time.monotonic()
        assert remaining > 0, f"advertised only {sorted(channels)} of {sorted(topics)}"
        frame = ws.recv(timeout=remaining)
        if isinstance(frame, str):
            message = json.loads(frame)
            if message.get("op") == "advertise":
                channels.update({c["topic"]: c for c in message["channels"]})
    return channels


def a_tap(i: int) -> Tap:
    taxels = np.zeros((12, 100), dtype=np.uint8)
    taxels[3, 10] = 200 + i % 50
    return Tap(taxels=taxels, x_mm=float(i), y_mm=0.0, contact=True, max_pressure=200.0)


def test_a_foxglove_client_sees_ports_as_they_appear_and_decodes_samples(
    processes: Processes, network: NetworkConfig
) -> None:
    port = free_port()
    bridge = processes.tmw("foxglove", "--port", str(port))
    assert wait_until(lambda: listening(port) or bridge.poll() is not None, 30.0), "the bridge never listened"
    assert bridge.poll() is None, bridge.communicate(timeout=5)
    with (
        Node("tactile_sensor", network) as node,
        connect(
            f"ws://127.0.0.1:{port}",
            subprotocols=SUBPROTOCOLS,
            open_timeout=10,  # type: ignore[list-item]
        ) as ws,
    ):
        assert ws.subprotocol in SUBPROTOCOLS
        pub = node.publisher("/tactile_sensor/taps", Tap)  # its token: the channels appear before data
        channels = advertised(ws, {"/tactile_sensor/taps", "/tactile_sensor/taps/heatmap"}, 20.0)
        taps, heat = channels["/tactile_sensor/taps"], channels["/tactile_sensor/taps/heatmap"]
        assert (taps["encoding"], taps["schemaEncoding"], taps["schemaName"]) == (
            "json",
            "jsonschema",
            "tactile.Tap/1",
        )
        assert "values" in json.loads(taps["schema"])["properties"]["taxels"]["items"]["properties"]
        assert (heat["encoding"], heat["schemaName"]) == ("protobuf", "foxglove.RawImage")
        ws.send(
            json.dumps(
                {
                    "op": "subscribe",
                    "subscriptions": [
                        {"id": 1, "channelId": taps["id"]},
                        {"id": 2, "channelId": heat["id"]},
                    ],
                }
            )
        )
        got: dict[int, bytes] = {}
        deadline = time.monotonic() + 30.0
        sent, last_sent = 0, 0.0
        # The subscription reaches the bridge a moment after it is sent: publish (20 a second, 300 at
        # most) until both subscriptions have had data.
        while len(got) < 2 and time.monotonic() < deadline:
            if sent < 300 and time.monotonic() - last_sent > 0.05:
                pub.publish(a_tap(sent))
                sent, last_sent = sent + 1, time.monotonic()
            try:
                frame = ws.recv(timeout=0.05)
            except TimeoutError:
                continue
            if isinstance(frame, bytes) and frame[0] == MESSAGE_DATA:
                subscription, _log_time = struct.unpack_from("<IQ", frame, 1)
                got.setdefault(subscription, frame[13:])
        assert set(got) == {1, 2}, f"after {sent} taps only subscriptions {sorted(got)} got data"
    sample = json.loads(got[1])
    assert 200 <= sample["taxels"][3]["values"][10] < 250 and sample["taxels"][0]["values"][0] == 0
    assert sample["_tmw"]["arrays"]["taxels"] == {"dtype": "|u1", "shape": [12, 100]}
    image = decode_raw_image(base64.b64decode(heat["schema"]), got[2])
    assert (image.width, image.height, image.encoding) == (100, 96, "rgb8")

    bridge.send_signal(signal.SIGINT)
    assert bridge.wait(timeout=20) == 0
    _, err = bridge.communicate(timeout=5)
    assert f"on ws://127.0.0.1:{port}" in err and "channel /tactile_sensor/taps/heatmap" in err, err
    assert "forwarded" in err, err
    assert not listening(port), "the server still listens after SIGINT"


def test_a_port_in_use_is_one_clear_error(processes: Processes) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        done = processes.run_tool("foxglove", "--port", str(busy.getsockname()[1]))
    assert done.returncode == 1
    assert done.stderr.startswith("error: the Foxglove server cannot listen on 127.0.0.1:"), done.stderr
    assert "choose another --port" in done.stderr
