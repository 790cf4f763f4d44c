"""Load beside a live experiment: ten publishers at full speed and a slow subscriber change nothing."""

from __future__ import annotations

import threading
import time

import zenoh

from modules.messages import SkinTap
from tactile_mw.examples import Tick
from tactile_mw.messages import encode
from tactile_mw.node import Node
from tactile_mw.ports import Latest
from tests.conftest import REPO
from tests.modules.apps import running_app
from tests.modules.test_distributed import in_process

STEPS = 6
PUBLISHERS = 10


def test_flooding_publishers_and_a_slow_subscriber_leave_the_experiment_unchanged(tmp_path) -> None:  # type: ignore[no-untyped-def]
    stop = threading.Event()
    sent = [0] * PUBLISHERS
    slow_seen: list[int] = []
    sets = (f"params.max_steps={STEPS}", "params.seed=5")
    with running_app(REPO / "configs" / "contour_following.yaml", tmp_path, *sets) as run:
        with Node("load", run.network(), announce=False) as node:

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
                code = run.wait(timeout=120)
            finally:
                stop.set()
                for thread in threads:
                    thread.join(timeout=10)
        assert code == 0, run.log[-3000:]
        results = run.results()
    assert min(sent) > 100, f"the flood did not flow: {sent}"
    expected = in_process("active", 0.9, 5, STEPS)
    assert [s["taps"] for s in results["steps"]] == [e.perception.decision.taps for e in expected]
    assert [s["perceived_angle_deg"] for s in results["steps"]] == [
        e.perception.decision.angle_deg for e in expected
    ]
    # The slow subscriber saw only some taps (newest wins), and did not hold the experiment back.
    assert 0 < len(slow_seen) < results["total_taps"]
