"""The emulated rig with a YARP skin: the GRBL emulator, and the fingertip under it on a real YARP skin port.

``python -m tests.yarp.gantry_skin --dir DIR --port /icub/skin/right_hand_comp`` is ``tests/hardware/rig.py``
(same world, same options, same ``DIR/rig.json`` at the end) with the tactile board replaced by a YARP
``BufferedPort<Vector>`` streaming 192-value compensated hand vectors (the index fingertip at 0-11): the
fingertip presses when the emulated gantry's z axis goes below the object's surface, at the gantry's machine
position. Frames go out at 50 Hz times ``--time-scale``, as the board emulator's do; a skin at rest is sent
at the real 50 Hz only (what a reader sees of rest does not depend on how fast it comes). Prints one JSON
line ``{"event": "ready", "gantry": ..., "skin": ...}`` and runs until SIGINT or SIGTERM.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Any

import yarp

from tactile_mw.errors import ModuleError
from tests.hardware.rig import FingertipOnGantry, rig_parser, run_rig
from tests.yarp.sim_skin import write_frame

RATE_HZ = 50.0
REST_FRAMES_AT_FULL_RATE = 10  # after a tap, so the reader re-arms at once


class YarpSkinStream:
    """The fingertip's frames, paced, on a YARP skin port of its own thread."""

    def __init__(self, source: FingertipOnGantry, name: str, time_scale: float) -> None:
        self.source = source
        self.name = name
        self.time_scale = time_scale
        self.sent = 0
        self._port: Any = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="yarp-skin-stream", daemon=True)

    @property
    def port(self) -> str:
        return self.name

    def start(self) -> YarpSkinStream:
        yarp.Network.init()
        self._port = yarp.BufferedPortVector()
        if not self._port.open(self.name):
            raise ModuleError(f"cannot open the YARP port {self.name} (is `yarpserver` running?)")
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        # A strict write to a reader that went away can wait on its connection: interrupt() lets it go.
        if self._port is not None:
            self._port.interrupt()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        if self._port is not None:
            self._port.close()
            self._port = None
        yarp.Network.fini()

    def _run(self) -> None:
        period = 1.0 / (RATE_HZ * self.time_scale)
        began = next_at = time.monotonic()
        at_rest = 0
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_at:
                self._stop.wait(next_at - now)
                continue
            next_at = max(next_at + period, now - 10 * period)  # a loaded machine: no burst to catch up
            frame = self.source.frame((now - began) * self.time_scale)
            at_rest = at_rest + 1 if not frame.any() else 0
            if at_rest <= REST_FRAMES_AT_FULL_RATE or at_rest % max(1, round(self.time_scale)) == 0:
                write_frame(self._port, frame)
                self.sent += 1


def main(argv: list[str] | None = None) -> int:
    parser = rig_parser(__doc__.splitlines()[0] if __doc__ else None)
    parser.add_argument("--port", default="/icub/skin/right_hand_comp")
    args = parser.parse_args(argv)
    return run_rig(args, lambda source: YarpSkinStream(source, args.port, args.time_scale))


if __name__ == "__main__":
    sys.exit(main())
