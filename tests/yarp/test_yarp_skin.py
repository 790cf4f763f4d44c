"""The yarp sensor backend against real YARP: a yarpserver and a BufferedPort<Vector> skin publisher.

The tactile sensor module runs with the real backend in a probe process (tests/yarp/module_probe.py)
inside the lab's namespace; the skin stand-in (tests/yarp/skin_publisher.py) publishes 192-value frames
at 50 Hz, and presses on request.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Any

import pytest

from tests.conftest import wait_until
from tests.yarp.lab import Helper, YarpLab

pytestmark = [pytest.mark.yarp, pytest.mark.slow]

SKIN = "/icub/skin/right_hand_comp"
CPU_WINDOW_S = 3.0


def probe(lab: YarpLab, log: str = "probe.log", **params: Any) -> Helper:
    config = {
        "pose_wait_s": 2.0,
        "backend": {
            "id": "yarp",
            "params": {"port": SKIN, "retry_s": 0.2, "name_server_timeout_s": 2.0, **params},
        },
    }
    helper = lab.helper(log, "tests.yarp.module_probe", "tactile_sensor", json.dumps(config))
    return helper


def skin(lab: YarpLab, *args: str, log: str = "skin.log") -> Helper:
    return skin_named(lab, SKIN, *args, log=log)


def skin_named(lab: YarpLab, name: str, *args: str, log: str = "skin-named.log") -> Helper:
    helper = lab.helper(log, "tests.yarp.skin_publisher", "--port", name, *args)
    helper.wait("ready", timeout=30)
    return helper


def sensor_status(helper: Helper) -> dict[str, Any]:
    return dict(helper.request("status", status=True)["data"])


def wait_sensor(helper: Helper, predicate: Any, timeout: float = 30.0) -> dict[str, Any]:
    last: dict[str, Any] = {}

    def check() -> bool:
        nonlocal last
        last = sensor_status(helper)
        return bool(predicate(last["backend"]))

    assert wait_until(check, timeout, interval=0.2), f"sensor status never matched: {last}"
    return last


def state(helper: Helper, command_id: int, status: str, x: float = 0.0, y: float = 0.0) -> None:
    helper.send(
        deliver="/motor_command/state",
        type="motor.State",
        msg={"command_id": command_id, "status": status, "x_mm": x, "y_mm": y},
    )


def tap_once(
    helper: Helper, publisher: Helper, command_id: int, x: float, y: float, frames: int = 100
) -> dict[str, Any]:
    state(helper, command_id, "moving", x, y)
    publisher.send(press=80, frames=frames)
    publisher.wait("pressed", timeout=30)
    state(helper, command_id, "tapped", x, y)
    return helper.wait("out", timeout=30, attr="taps", command_id=command_id)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def test_two_second_presses_are_one_tap_each_with_their_command_and_pose(yarp_lab: YarpLab) -> None:
    publisher = skin(yarp_lab)
    sensor = probe(yarp_lab)
    sensor.wait("started", timeout=60)
    wait_sensor(sensor, lambda s: s["connected"])
    first = tap_once(sensor, publisher, 5, 1.5, -2.0)
    publisher.send(press=0, frames=25)  # the skin at rest between taps
    publisher.wait("pressed", timeout=30)
    second = tap_once(sensor, publisher, 6, 3.0, 4.0, frames=120)
    for tap, (x, y) in ((first, (1.5, -2.0)), (second, (3.0, 4.0))):
        assert (tap["x_mm"], tap["y_mm"], tap["contact"], tap["max_pressure"]) == (x, y, True, 80.0)
        taxels = tap["taxels"]
        assert len(taxels) == 12 and all(len(row) == 100 for row in taxels)
        assert all(row[:5] == [0] * 5 and row[5:] == [80] * 95 for row in taxels)
    # The press outlasts its 100-frame window by 5 (first) and 25 (second) frames: no tap of its own.
    publisher.send(press=0, frames=110)
    publisher.wait("pressed", timeout=30)
    status = sensor_status(sensor)
    assert [t["command_id"] for t in sensor.of("out") if t["attr"] == "taps"] == [5, 6]
    assert status["taps"] == 2 and status["backend"]["taps"] == 2 and status["backend"]["unmatched"] == 0
    assert status["pose_unknown"] == 0 and not [e for e in sensor.of("out") if e["attr"] == "reflex"]


def test_the_raw_convention_and_another_finger_come_from_config(yarp_lab: YarpLab) -> None:
    publisher = skin(yarp_lab, "--raw")
    sensor = probe(yarp_lab, convention="raw", part="middle")
    sensor.wait("started", timeout=60)
    wait_sensor(sensor, lambda s: s["connected"])
    # Index-finger pressure is another part's: no tap. Then the middle finger (taxels 12-23).
    publisher.send(press=90, frames=40, first=0, count=12)
    publisher.wait("pressed", timeout=30)
    state(sensor, 2, "moving")
    publisher.send(press=90, frames=100, first=12, count=12)
    publisher.wait("pressed", timeout=30)
    state(sensor, 2, "tapped", 7.0, 8.0)
    tap = sensor.wait("out", timeout=30, attr="taps")
    assert tap["command_id"] == 2 and tap["max_pressure"] == 90.0 and tap["taxels"][0][:5] == [0] * 5
    # A tap command that never touches still gets its tap (the last window of frames), without contact.
    state(sensor, 3, "moving")
    state(sensor, 3, "tapped", 9.0, 9.0)
    untouched = sensor.wait("out", timeout=30, attr="taps", command_id=3)
    assert (untouched["contact"], untouched["max_pressure"], untouched["x_mm"]) == (False, 0.0, 9.0)
    status = sensor_status(sensor)
    assert status["taps"] == 2 and status["backend"]["contactless"] == 1 and status["backend"]["taps"] == 1


def test_a_skin_port_that_appears_late_or_restarts_is_reconnected(yarp_lab: YarpLab) -> None:
    sensor = probe(yarp_lab)
    sensor.wait("started", timeout=60)
    waiting = wait_sensor(sensor, lambda s: s["state"] == "waiting")
    assert waiting["backend"]["connected"] is False and SKIN in waiting["backend"]["detail"]
    publisher = skin(yarp_lab)
    wait_sensor(sensor, lambda s: s["connected"])
    tap_once(sensor, publisher, 1, 0.0, 0.0)
    yarp_lab.stop(publisher.proc)
    gone = wait_sensor(sensor, lambda s: not s["connected"])
    assert "went away" in gone["backend"]["detail"] or gone["backend"]["state"] == "waiting"
    publisher = skin(yarp_lab, log="skin-again.log")
    wait_sensor(sensor, lambda s: s["connected"] and s["connects"] == 2)
    tap_once(sensor, publisher, 2, 1.0, 1.0)
    log = yarp_lab.log_of(sensor)
    assert f"waiting for the skin port {SKIN}" in log and f"connected to {SKIN}" in log


def test_a_restarted_name_server_is_found_again_without_spinning(lab: YarpLab) -> None:
    server = lab.yarpserver()
    publisher = skin(lab)
    sensor = probe(lab)
    sensor.wait("started", timeout=60)
    wait_sensor(sensor, lambda s: s["connected"])
    lab.stop(publisher.proc)
    lab.stop(server)
    wait_sensor(sensor, lambda s: s["state"] == "no name server")
    before = cpu_seconds(sensor.proc.pid)
    started = time.monotonic()
    time.sleep(CPU_WINDOW_S)  # a measurement window, not synchronisation
    used = (cpu_seconds(sensor.proc.pid) - before) / (time.monotonic() - started)
    assert used < 0.5, f"the backend spins without a name server: {used:.0%} of a core"
    lab.yarpserver("yarpserver-again.log")
    publisher = skin(lab, log="skin-again.log")
    wait_sensor(sensor, lambda s: s["connected"] and s["connects"] == 2)
    tap_once(sensor, publisher, 3, 2.0, 2.0)


def test_without_a_name_server_the_module_fails_in_one_line(lab: YarpLab) -> None:
    router = lab.tmw("router.log", "router", "--listen", "tcp/127.0.0.1:7447")
    lab.wait_log(router, "router listening on")
    result = lab.run_tmw(
        "run",
        "tactile_sensor",
        "--connect",
        "tcp/127.0.0.1:7447",
        "--set",
        "backend.id=yarp",
        "--set",
        "backend.params.name_server_timeout_s=1",
        timeout=60,
    )
    assert result.returncode == 1, result.stderr
    ours = [line for line in result.stderr.splitlines() if "no YARP name server answers" in line]
    assert len(ours) == 1 and "start `yarpserver`" in ours[0], result.stderr


def test_a_vector_of_the_wrong_length_is_dropped_and_reported(yarp_lab: YarpLab) -> None:
    publisher = skin(yarp_lab, "--length", "10")
    sensor = probe(yarp_lab)
    sensor.wait("started", timeout=60)
    wait_sensor(sensor, lambda s: s["connected"])
    state(sensor, 1, "moving")
    publisher.send(press=255, frames=100, first=0, count=10)
    publisher.wait("pressed", timeout=30)
    status = wait_sensor(sensor, lambda s: s["wrong_length"] >= 100)
    assert status["taps"] == 0 and status["reflexes"] == 0 and status["backend"]["taps"] == 0
    assert not sensor.of("out")
    log = yarp_lab.log_of(sensor)
    assert log.count("sends 10 values per frame, the hand layout needs 192") == 1, log


def test_a_skin_port_name_that_does_not_exist_is_waited_for_and_reported_in_one_line(
    yarp_lab: YarpLab,
) -> None:
    wrong = "/icub/skin/right_hand"  # the real port is SKIN: "_comp" left out
    skin(yarp_lab)
    sensor = probe(yarp_lab, port=wrong)
    sensor.wait("started", timeout=60)
    started = time.monotonic()
    line = yarp_lab.wait_log(sensor.proc, r"^.*no YARP port named .*$", timeout=30)
    waited = time.monotonic() - started
    assert 4.0 < waited < 25.0, f"reported after {waited:.1f} s, not after the default 5 s"
    assert f"no YARP port named {wrong} for 5 s; check the name with `yarp name list`" in line[0], line[0]
    assert "set the backend's params.port" in line[0] and "still waiting" in line[0]
    status = sensor_status(sensor)["backend"]
    assert (status["connected"], status["state"], status["port"]) == (False, "waiting", wrong)
    assert "`yarp name list`" in status["detail"]
    # It keeps waiting: once a port of that name appears, it connects and taps flow.
    publisher = skin_named(yarp_lab, wrong)
    wait_sensor(sensor, lambda s: s["connected"])
    tap_once(sensor, publisher, 1, 0.0, 0.0)
    assert yarp_lab.log_of(sensor).count("no YARP port named") == 1, yarp_lab.log_of(sensor)
