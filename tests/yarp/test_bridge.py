"""`tmw bridge yarp` against real YARP: `yarp read`/`yarp write` and a Vector publisher on one side,
tactile-mw modules and tools on the other, all in the lab's namespace with a router on its loopback."""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
from pathlib import Path

import pytest
import yaml

from tests.yarp.lab import YarpLab

pytestmark = [pytest.mark.yarp, pytest.mark.slow]

ROUTER = "tcp/127.0.0.1:7447"
SKIN = "/icub/skin/right_hand_comp"


def start_router(lab: YarpLab) -> subprocess.Popen[str]:
    router = lab.tmw("router.log", "router", "--listen", ROUTER)
    lab.wait_log(router, "router listening on")
    return router


def start_bridge(
    lab: YarpLab, links: list[dict[str, object]], log: str = "bridge.log"
) -> subprocess.Popen[str]:
    path = lab.workdir / "bridge.yaml"
    path.write_text(yaml.safe_dump({"name": "yarp_bridge", "retry_s": 0.2, "links": links}))
    bridge = lab.tmw(log, "bridge", "yarp", str(path), "--connect", ROUTER)
    lab.wait_log(bridge, r"bridge yarp_bridge ready: \d+ links")
    return bridge


def echo(lab: YarpLab, port: str, count: int) -> list[dict[str, object]]:
    """``count`` samples of a tactile-mw port, whole, as `tmw echo --json` prints them."""
    result = lab.run_tmw(
        "echo",
        port,
        "--count",
        str(count),
        "--json",
        "--full",
        "--timeout",
        "60",
        "--connect",
        ROUTER,
        timeout=90,
    )
    assert result.returncode == 0, result.stderr
    return [json.loads(line) for line in result.stdout.strip().splitlines()]


def test_tactile_mw_ticks_reach_yarp_read_and_yarp_write_reaches_tactile_mw(yarp_lab: YarpLab) -> None:
    start_router(yarp_lab)
    bridge = start_bridge(
        yarp_lab,
        [
            {
                "yarp": "/tmw/ticks:o",
                "direction": "to_yarp",
                "tmw": "/ticker/ticks",
                "type": "tmw.Tick",
                "fields": ["count", "values", "label"],
            },
            {
                "yarp": "/tmw/ticks:i",
                "direction": "from_yarp",
                "tmw": "/yarp/ticks",
                "type": "tmw.Tick",
                "fields": ["count", "values"],
                "fixed": {"label": "from yarp"},
            },
        ],
    )
    reader = yarp_lab.start("yarp-read.log", "yarp", "read", "/reader", "/tmw/ticks:o")
    yarp_lab.wait_log(reader, "Port /reader active")
    ticker = yarp_lab.tmw(
        "ticker.log",
        "run",
        "ticker",
        "--connect",
        ROUTER,
        "--set",
        "period_s=0.05",
        "--set",
        "size=2",
        "--set",
        "label=tick",
    )
    line = yarp_lab.wait_log(reader, r'^(\d+) \(([-\d.e ]+)\) "?tick"?$')
    count = int(line.group(1))
    assert [float(v) for v in line.group(2).split()] == [count, count + 1]  # the ticker's values
    yarp_lab.stop(ticker)

    echo = yarp_lab.tmw(
        "echo.log",
        "echo",
        "/yarp/ticks",
        "--count",
        "1",
        "--json",
        "--full",
        "--timeout",
        "90",
        "--connect",
        ROUTER,
    )
    # `yarp write` sends each line it reads as a Bottle; the bridge's port takes it as a typed Tick. Until
    # `tmw echo` has subscribed a Tick reaches nobody, so write again (bounded) until it has one.
    for _ in range(30):
        written = yarp_lab.run("yarp", "write", "/writer", "/tmw/ticks:i", stdin="9 (1.5 2.5)\n", timeout=30)
        assert written.returncode == 0, written.stderr
        with contextlib.suppress(subprocess.TimeoutExpired):
            echo.wait(timeout=1.0)
        if echo.poll() is not None:
            break
    assert echo.poll() == 0, yarp_lab.log(echo)
    sample = json.loads(yarp_lab.log(echo).strip().splitlines()[-1])
    assert sample["count"] == 9 and sample["values"] == [1.5, 2.5] and sample["label"] == "from yarp"

    # A bottle that does not fit the mapping is counted and logged once; the bridge keeps running.
    yarp_lab.run("yarp", "write", "/writer2", "/tmw/ticks:i", stdin="not a tick\nnor this\n", timeout=30)
    yarp_lab.wait_log(bridge, "dropped a message on /tmw/ticks:i")
    assert bridge.poll() is None
    assert yarp_lab.log(bridge).count("dropped a message on /tmw/ticks:i") == 1


def test_a_yarp_vector_stream_is_mirrored_and_kept_connected(yarp_lab: YarpLab) -> None:
    start_router(yarp_lab)
    start_bridge(
        yarp_lab,
        [
            {
                "yarp": "/tmw/skin:i",
                "direction": "from_yarp",
                "tmw": "/skin/frames",
                "type": "tmw.Tick",
                "carrier": "vector",
                "fields": ["values"],
                "fixed": {"count": 0},
                "connect": SKIN,
            },
            {
                "yarp": "/tmw/skin:o",
                "direction": "to_yarp",
                "tmw": "/skin/frames",
                "type": "tmw.Tick",
                "carrier": "vector",
                "fields": ["values"],
            },
        ],
    )
    # The skin port appears after the bridge: the bridge connects it as soon as it exists.
    publisher = yarp_lab.helper("skin.log", "tests.yarp.skin_publisher", "--port", SKIN)
    publisher.wait("ready", timeout=30)
    reader = yarp_lab.start("yarp-read.log", "yarp", "read", "/reader", "/tmw/skin:o")
    samples = echo(yarp_lab, "/skin/frames", 1)
    (frame,) = samples
    assert len(frame["values"]) == 192 and set(frame["values"]) == {0.0}
    # ...and back out as a YARP Vector that `yarp read` prints: 192 numbers.
    line = yarp_lab.wait_log(reader, r"^((?:-?[\d.]+ ){191}-?[\d.]+)$")
    assert len(line.group(1).split()) == 192
    # The publisher restarts: the bridge connects the new one.
    yarp_lab.stop(publisher.proc)
    publisher = yarp_lab.helper("skin-again.log", "tests.yarp.skin_publisher", "--port", SKIN)
    publisher.wait("ready", timeout=30)
    publisher.send(press=42, frames=2000)
    samples = echo(yarp_lab, "/skin/frames", 5)
    assert any(f["values"][:12] == [42.0] * 12 for f in samples)


def test_without_a_name_server_the_bridge_fails_in_one_line(lab: YarpLab, tmp_path: Path) -> None:
    start_router(lab)
    path = tmp_path / "bridge.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name_server_timeout_s": 1,
                "links": [
                    {
                        "yarp": "/tmw/t:o",
                        "direction": "to_yarp",
                        "tmw": "/t/ticks",
                        "type": "tmw.Tick",
                        "fields": ["count"],
                    }
                ],
            }
        )
    )
    result = lab.run_tmw("bridge", "yarp", str(path), "--connect", ROUTER, timeout=60)
    assert result.returncode == 1
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and "no YARP name server answers" in errors[0], result.stderr
    assert re.search("start `yarpserver`", errors[0])
