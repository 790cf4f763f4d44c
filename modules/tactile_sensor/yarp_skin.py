"""Sensor backend for a real iCub skin through YARP (``id: yarp``).

The iCub skin publishes a ``yarp::sig::Vector`` per hand at 50 Hz: 192 values, of which each fingertip is
12 (index 0-11, middle 12-23, ring 24-35, little 36-47, thumb 48-59) and the palm 96-191. On the
compensated port (``.../skin/right_hand_comp``) 0 is no pressure and higher is more; on the raw port 255 is
no pressure and lower is more. :class:`TapSegmenter` turns the chosen part's stream into taps: a tap starts
when any taxel exceeds ``start_threshold``, lasts ``samples`` frames beginning ``pre_samples`` frames before
the onset (the thesis's 2 s windows), and the next tap waits until the skin has been released.

Each tap carries the id of the motor command in motion at its onset (from motor command's state port, as
the replay backend does), so the module stamps it with that command's pose. A command that reports
``tapped`` without a tap having touched still gets one, without contact: the last window of frames.

The backend keeps its YARP connection up by itself: a skin port that appears late or restarts, or a name
server that restarts, is reconnected within ``retry_s``; ``tmw rpc tactile_sensor status`` says under
``backend`` whether it is connected and counts what it dropped. A skin port the name server does not know
(a wrong ``params.port``, or a robot whose skin is not running) is waited for; after
``missing_port_report_s`` one warning names the port and ``yarp name list`` as the way to check it.
A quiet skin is read every ``quiet_poll_s``, a few frames at a time; a tap being cut every ``poll_s``.
The segmenter is pure Python, so it is tested without YARP; only :class:`YarpSkin` imports the YARP
bindings.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections import OrderedDict, deque
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from modules.backends import BackendParams, SensorBackend
from modules.messages import MotorState, SkinTap
from tactile_mw.bridge.yarp_support import (
    import_yarp,
    name_server_answers,
    open_port,
    release,
    start_network,
)
from tactile_mw.errors import ConfigError, ModuleError
from tactile_mw.node import NodeProtocol
from tactile_mw.rpc import Executor

log = logging.getLogger("modules.tactile_sensor.yarp")

#: Where each part of an iCub hand sits in the skin vector: (first taxel, taxels).
HAND_PARTS: dict[str, tuple[int, int]] = {
    "index": (0, 12),
    "middle": (12, 12),
    "ring": (24, 12),
    "little": (36, 12),
    "thumb": (48, 12),
    "palm": (96, 96),
    "hand": (0, 192),  # the whole hand, for the tactile sensor's ``hand`` layout (modules/hand.py)
}
HAND_VECTOR_LENGTH = 192
NO_PRESSURE_RAW = 255.0
COMMANDS_KEPT = 64


class TapSegmenter:
    """Cuts a 50 Hz stream of pressure frames into fixed-length taps triggered by contact onset.

    After a tap is cut, the segmenter re-arms only once every taxel has stayed at or below
    ``release_threshold`` for ``release_samples`` frames, so a press longer than one tap window gives one
    tap, not a second one made of its last frames. It also starts unarmed: a module started mid-press does
    not cut a tap out of the middle of it.
    """

    def __init__(
        self,
        n_taxels: int,
        samples: int,
        pre_samples: int,
        start_threshold: float,
        release_threshold: float | None = None,
        release_samples: int = 3,
    ) -> None:
        if not 0 <= pre_samples < samples:
            raise ConfigError("pre_samples must be at least 0 and less than samples")
        if release_samples < 1:
            raise ConfigError("release_samples must be at least 1")
        self.n_taxels = n_taxels
        self.samples = samples
        self.pre_samples = pre_samples
        self.start_threshold = start_threshold
        self.release_threshold = start_threshold if release_threshold is None else release_threshold
        if self.release_threshold > start_threshold:
            raise ConfigError("release_threshold must not be above start_threshold")
        self.release_samples = release_samples
        self._history: deque[np.ndarray] = deque(maxlen=pre_samples + 1)
        self._current: list[np.ndarray] | None = None
        self._released = 0
        #: The time (as passed to :meth:`push`) of the onset frame of the tap being cut or last cut.
        self.onset_s = 0.0
        # The last window of frames whatever happened, for a tap without contact; read from another thread.
        self._recent: deque[np.ndarray] = deque(maxlen=samples)
        self._recent_lock = threading.Lock()

    @property
    def armed(self) -> bool:
        return self._current is None and self._released >= self.release_samples

    @property
    def cutting(self) -> bool:
        """Whether a tap has begun and is not complete yet."""
        return self._current is not None

    def last_window(self) -> np.ndarray:
        """The last ``samples`` frames as a (n_taxels, samples) uint8 tap, zeros before the first frame."""
        with self._recent_lock:
            frames = list(self._recent)
        padding = [np.zeros(self.n_taxels)] * (self.samples - len(frames))
        return np.rint(np.stack(padding + frames, axis=1)).astype(np.uint8)

    def push(self, frame: np.ndarray, at: float = 0.0) -> np.ndarray | None:
        """Add one frame of pressures (taken at time ``at``); returns a (n_taxels, samples) uint8 tap when
        one is complete."""
        frame = np.clip(np.asarray(frame, dtype=np.float64), 0, 255)
        if frame.shape != (self.n_taxels,):
            raise ModuleError(f"a skin frame needs {self.n_taxels} taxels, got shape {frame.shape}")
        peak = frame.max()
        with self._recent_lock:
            self._recent.append(frame)
        if self._current is not None:
            self._current.append(frame)
            if len(self._current) < self.samples:
                return None
            tap = np.stack(self._current[: self.samples], axis=1)
            self._current = None
            self._released = 0
            self._history.clear()
            return np.rint(tap).astype(np.uint8)
        armed = self.armed
        self._released = self._released + 1 if peak <= self.release_threshold else 0
        self._history.append(frame)
        if armed and peak > self.start_threshold:
            self._current = list(self._history)
            self._history.clear()
            self.onset_s = at
        return None


Convention = Literal["compensated", "raw"]
HandPart = Literal["index", "middle", "ring", "little", "thumb", "palm", "hand"]


class YarpSkinParams(BackendParams):
    port: str = Field(default="/icub/skin/right_hand_comp", description="the YARP skin port to read")
    local_port: str = Field(default="/tactile_mw/skin:i", description="the YARP port this backend opens")
    convention: Convention = Field(
        default="compensated",
        description="compensated: 0 = no pressure, higher = more; raw: 255 = no pressure, lower = more",
    )
    part: HandPart = Field(default="index", description="the part of the hand whose taxels make the taps")
    vector_length: int = Field(
        default=HAND_VECTOR_LENGTH, ge=1, description="values per frame of the hand's skin port"
    )
    samples: int = Field(default=100, ge=2, description="frames per tap (2 s at 50 Hz)")
    pre_samples: int = Field(default=5, ge=0, description="frames kept from before the onset")
    start_threshold: float = Field(default=5.0, ge=0, description="pressure that starts a tap")
    release_threshold: float | None = Field(
        default=None, ge=0, description="pressure the skin must fall to before the next tap (default: start)"
    )
    release_samples: int = Field(default=3, ge=1, description="frames at rest that re-arm the segmenter")
    sample_rate_hz: float = Field(default=50.0, gt=0)
    match_slack_s: float = Field(
        default=0.5, ge=0, description="a tap's onset this close to a command's motion belongs to it"
    )
    contactless_wait_s: float | None = Field(
        default=None,
        ge=0,
        description="how long after a command's `tapped` a tap that never touched is given up on and sent "
        "as its last window of frames (default: one tap window plus match_slack_s)",
    )
    name_server_timeout_s: float = Field(
        default=3.0, gt=0, description="how long to look for the YARP name server at start"
    )
    retry_s: float = Field(default=1.0, gt=0, description="time between reconnection attempts")
    missing_port_report_s: float = Field(
        default=5.0,
        gt=0,
        description="how long the skin port may be missing from the name server before a warning says so",
    )
    poll_s: float = Field(
        default=0.005, gt=0, description="wait between reads of the port while a tap is cut"
    )
    quiet_poll_s: float = Field(
        default=0.05,
        gt=0,
        description="wait between reads while no tap is being cut: a quiet skin is read a few frames at a "
        "time (idle CPU), and only a tap's onset is seen up to this much later",
    )

    @model_validator(mode="after")
    def _fits(self) -> YarpSkinParams:
        first, count = HAND_PARTS[self.part]
        if first + count > self.vector_length:
            raise ValueError(
                f"part {self.part} is taxels {first}-{first + count - 1}, past the end of a "
                f"{self.vector_length}-value skin vector; fix vector_length or part"
            )
        if not 0 <= self.pre_samples < self.samples:
            raise ValueError("pre_samples must be at least 0 and less than samples")
        if self.release_threshold is not None and self.release_threshold > self.start_threshold:
            raise ValueError("release_threshold must not be above start_threshold")
        return self


class YarpSkin(SensorBackend):
    """Reads a YARP skin port on its own thread, cuts taps, and matches each to its motor command."""

    Params = YarpSkinParams
    params: YarpSkinParams

    def __init__(self, params: YarpSkinParams) -> None:
        super().__init__(params)
        first, count = HAND_PARTS[params.part]
        self.taxels = slice(first, first + count)
        self.segmenter = TapSegmenter(
            count,
            params.samples,
            params.pre_samples,
            params.start_threshold,
            params.release_threshold,
            params.release_samples,
        )
        self.state = "starting"
        self.detail = ""
        self.counts = {
            "frames": 0,
            "taps": 0,
            "contactless": 0,
            "wrong_length": 0,
            "unmatched": 0,
            "connects": 0,
        }
        self._answered: deque[int] = deque(maxlen=COMMANDS_KEPT)  # commands that got their tap
        self._timers: list[threading.Timer] = []
        self._wrong_lengths_logged: set[int] = set()
        self._last_frame_at: float | None = None
        self._missing_since: float | None = None  # when the skin port was first found missing, this wait
        self._missing_reported = False
        # command id -> [start of its motion, end or None], in the order the commands began
        self._commands: OrderedDict[int, list[float | None]] = OrderedDict()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._port: Any = None
        self._yarp: Any = None

    # -- start and stop -----------------------------------------------------------------------------
    def open(self, node: NodeProtocol, call_soon: Executor) -> None:
        yarp = import_yarp("the yarp sensor backend")
        start_network(yarp, self.params.name_server_timeout_s, "this module")
        self._yarp = yarp
        self._call_soon = call_soon
        port = yarp.BufferedPortVector()
        port.setStrict(True)  # every frame, in order: a tap is a run of consecutive frames
        try:
            open_port(port, self.params.local_port, "params.local_port")
        except ModuleError:
            self.close()
            raise
        self._port = port

        self._thread = threading.Thread(target=self._read_loop, name="yarp-skin", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        for timer in self._timers:
            timer.cancel()
        if self._thread is not None:
            self._thread.join(timeout=self.params.name_server_timeout_s + 2.0)
        release(self._yarp, self._port)
        self._port = self._yarp = None

    def status(self) -> dict[str, Any]:
        age = None if self._last_frame_at is None else round(time.monotonic() - self._last_frame_at, 3)
        return {
            "connected": self.state == "connected",
            "state": self.state,
            "detail": self.detail,
            "port": self.params.port,
            "last_frame_age_s": age,
            **self.counts,
        }

    # -- the YARP side (the reader thread) ----------------------------------------------------------
    def _set_state(self, state: str, detail: str, level: int = logging.WARNING) -> None:
        if (state, detail) == (self.state, self.detail):
            return
        self.state, self.detail = state, detail
        if state == "connected":
            log.info("yarp skin: %s", detail)
        elif level < logging.WARNING:
            log.log(level, "yarp skin: %s", detail)
        else:
            log.warning("yarp skin: %s; retrying every %g s", detail, self.params.retry_s)

    def _read_loop(self) -> None:
        next_attempt = 0.0
        while not self._stop.is_set():
            if self._port.getInputCount() == 0:
                if self.state == "connected":
                    self._set_state("disconnected", f"{self.params.port} went away")
                now = time.monotonic()
                if now >= next_attempt:
                    next_attempt = now + self.params.retry_s
                    self._connect()
            if not self._drain():
                self._stop.wait(self.params.poll_s if self.segmenter.cutting else self.params.quiet_poll_s)

    def _connect(self) -> None:
        yarp, p = self._yarp, self.params
        if not name_server_answers(yarp, min(p.retry_s, 1.0)):
            self._set_state("no name server", "no YARP name server answers (is `yarpserver` running?)")
            self._missing_since, self._missing_reported = None, False
            return
        if not yarp.Network.queryName(p.local_port).isValid():
            # The name server restarted and forgot this port: register it again.
            self._port.close()
            if not self._port.open(p.local_port):
                self._set_state("no local port", f"could not register {p.local_port} again")
                return
        if not yarp.Network.exists(p.port, True):
            self._port_missing()
            return
        self._missing_since, self._missing_reported = None, False
        if not yarp.Network.connect(p.port, p.local_port, "", True):
            self._set_state("waiting", f"could not connect {p.port} to {p.local_port}")
            return
        self.counts["connects"] += 1
        self._set_state("connected", f"connected to {p.port}")

    def _port_missing(self) -> None:
        """Wait for the skin port; once it has been missing ``missing_port_report_s``, say so in one line."""
        p, now = self.params, time.monotonic()
        if self._missing_since is None:
            self._missing_since = now
        if self._missing_reported:
            return
        if now - self._missing_since < p.missing_port_report_s:
            # A skin port may well appear after this module: not a warning yet.
            self._set_state("waiting", f"waiting for the skin port {p.port} to appear", logging.INFO)
            return
        self._missing_reported = True
        self.state = "waiting"
        self.detail = (
            f"no YARP port named {p.port} for {p.missing_port_report_s:g} s; check the name with "
            "`yarp name list` and set the backend's params.port"
        )
        log.warning(
            "yarp skin: %s (still waiting: it connects when the port appears, retrying every %g s)",
            self.detail,
            p.retry_s,
        )

    def _drain(self) -> bool:
        """Read every frame waiting; whether there was one."""
        got = False
        while (vector := self._port.read(False)) is not None:
            got = True
            self._frame(vector, time.monotonic())
        return got

    def _frame(self, vector: Any, at: float) -> None:
        self.counts["frames"] += 1
        self._last_frame_at = at
        size = vector.size()
        if size != self.params.vector_length:
            # Never read past the vector's end: YARP's Python Vector does no bounds check.
            self.counts["wrong_length"] += 1
            if size not in self._wrong_lengths_logged:
                self._wrong_lengths_logged.add(size)
                log.warning(
                    "yarp skin: %s sends %d values per frame, the hand layout needs %d; is it a hand's "
                    "skin port (e.g. /icub/skin/right_hand_comp)? Those frames are dropped",
                    self.params.port,
                    size,
                    self.params.vector_length,
                )
            return
        values = np.array([vector[i] for i in range(self.taxels.start, self.taxels.stop)])
        if self.params.convention == "raw":
            values = NO_PRESSURE_RAW - values
        tap = self.segmenter.push(values, at)
        if tap is not None:
            self._call_soon(functools.partial(self._tap_done, tap, self.segmenter.onset_s))

    # -- the module's thread --------------------------------------------------------------------------
    def robot_state(self, state: MotorState) -> None:
        """Motor command's state, from the module's ``motor_state`` input (on the module's thread)."""
        self._on_motor_state(state, time.monotonic())

    def _on_motor_state(self, state: MotorState, at: float) -> None:
        if state.status == "moving":
            self._commands[state.command_id] = [at, None]
            while len(self._commands) > COMMANDS_KEPT:
                self._commands.popitem(last=False)
        elif state.command_id in self._commands and self._commands[state.command_id][1] is None:
            self._commands[state.command_id][1] = at
        if state.status == "tapped":
            p = self.params
            wait = p.samples / p.sample_rate_hz + p.match_slack_s
            self._check_later(
                state.command_id, wait if p.contactless_wait_s is None else p.contactless_wait_s
            )

    def _check_later(self, command_id: int, delay: float) -> None:
        self._timers = [t for t in self._timers if t.is_alive()]
        timer = threading.Timer(
            delay, self._call_soon, args=(functools.partial(self._tap_without_contact, command_id),)
        )
        timer.daemon = True
        self._timers.append(timer)
        timer.start()

    def _tap_without_contact(self, command_id: int) -> None:
        """A tap command whose tap never touched still gets its tap: the frames of its last window."""
        if command_id in self._answered or self._stop.is_set():
            return
        if self.segmenter.cutting:  # a tap is being cut; it may be this command's
            self._check_later(command_id, self.params.match_slack_s or 0.1)
            return
        self.counts["contactless"] += 1
        self._send(self.segmenter.last_window(), command_id)

    def _command_at(self, onset: float) -> int:
        """The command whose motion the onset falls in (the latest to start, if several)."""
        slack = self.params.match_slack_s
        found = 0
        for command_id, (start, end) in self._commands.items():
            if start is not None and start - slack <= onset and (end is None or onset <= end + slack):
                found = command_id
        return found

    def _tap_done(self, tap: np.ndarray, onset: float) -> None:
        command_id = self._command_at(onset)
        self.counts["taps"] += 1
        if command_id == 0:
            self.counts["unmatched"] += 1
            if self.counts["unmatched"] == 1:
                log.warning(
                    "yarp skin: a tap came while no motor command was moving (the sensor's motor_state "
                    "input); it goes out with command_id 0 and the last known pose (counted as unmatched)"
                )
        self._send(tap, command_id)

    def _send(self, tap: np.ndarray, command_id: int) -> None:
        if command_id:
            self._answered.append(command_id)
        self.deliver(SkinTap(taxels=tap, command_id=command_id, sample_rate_hz=self.params.sample_rate_hz))
