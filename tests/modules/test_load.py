"""Load beside a live experiment: ten publishers at full speed and a slow subscriber change nothing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import zenoh

from modules.messages import SkinTap
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.network import NetworkConfig
from tactile_mw.node import Node
from tactile_mw.ports import Latest
from tests.conftest import REPO, free_port
from tests.modules.test_distributed import in_process

STEPS = 6
PUBLISHERS = 10


def test_flooding_publishers_and_a_slow_subscriber_leave_the_experiment_unchanged(tmp_path: Path) -> None:
    endpoint, namespace = f"tcp/127.0.0.1:{free_port()}", f"l{uuid.uuid4().hex[:8]}"
    args = [
        "--set",
        f"router.listen=[{endpoint}]",
        "--set",
        f"network.namespace={namespace}",
        "--out",
        str(tmp_path),
    ]
    args += ["--set", f"params.max_steps={STEPS}", "--set", "params.seed=5"]
    log = (tmp_path / "launch.log").open("w")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tactile_mw.cli.main",
            "launch",
            str(REPO / "configs" / "contour_following.yaml"),
            *args,
        ],
        cwd=REPO,
        stdout=log,
        stderr=subprocess.STDOUT,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    stop = threading.Event()
    sent = [0] * PUBLISHERS
    slow_seen: list[int] = []
    try:
        network = NetworkConfig(connect=[endpoint], namespace=namespace, connect_timeout_s=20)
        with Node("load", network, announce=False) as node:

            def flood(index: int) -> None:
                payload = encode(Tick(count=index, values=[float(index)] * 64))
                publisher = node.session.declare_publisher(
                    node.key(f"/load/p{index}"), congestion_control=zenoh.CongestionControl.DROP
                )
                deadline = time.monotonic() + 60  # bounded even if the application never ends
                while not stop.is_set() and time.monotonic() < deadline:
                    publisher.put(payload)
                    sent[index] += 1
                publisher.undeclare()

            def slow(tap: SkinTap) -> None:
                slow_seen.append(tap.command_id)
                stop.wait(0.2)  # a subscriber far slower than the taps come

            node.subscriber("/sim_world/skin", SkinTap, Latest(1), callback=slow)
            for index in range(PUBLISHERS):
                node.subscriber(f"/load/p{index}", Tick, Latest(1))  # someone listens to the flood
            threads = [threading.Thread(target=flood, args=(i,), daemon=True) for i in range(PUBLISHERS)]
            for thread in threads:
                thread.start()
            try:
                code = proc.wait(timeout=120)
            finally:
                stop.set()
                for thread in threads:
                    thread.join(timeout=10)
        assert code == 0, (tmp_path / "launch.log").read_text()[-3000:]
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=15)
        log.close()
    assert min(sent) > 100, f"the flood did not flow: {sent}"
    results = json.loads((tmp_path / "results.json").read_text())
    expected = in_process("active", 0.9, 5, STEPS)
    assert [s["taps"] for s in results["steps"]] == [e.perception.decision.taps for e in expected]
    assert [s["perceived_angle_deg"] for s in results["steps"]] == [
        e.perception.decision.angle_deg for e in expected
    ]
    # The slow subscriber saw only some taps (newest wins), and did not hold the experiment back.
    assert 0 < len(slow_seen) < results["total_taps"]
