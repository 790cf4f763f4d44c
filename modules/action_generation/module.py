"""Action generation (the thesis's action selection): decisions into the next movement.

- ``reposition``: move along the perceived edge normal by the distance active perception asked for
  (eq. 3.12), so the edge comes under the fingertip's centre.
- ``tap_again`` (passive perception): tap where the fingertip is.
- ``decided``: wait for the controller's :class:`StepControl`; if it says proceed, take one exploration step
  along the edge, at the perceived angle + 90 degrees (Algorithm 2), and tap there.

It owns the motor commands of an exploration: the application connects motor command's ``commands`` to
this module's ``moves`` (and to nothing else), so command ids increase without coordination. The
controller moves the fingertip only in a data collection, an application without action generation.

Its exploration survives a crash (:meth:`tactile_mw.module.Module.save_state`): it checkpoints the step,
whether it is exploring and the decision waiting for the controller each time one of them changes, before
the command that follows goes out, and reserves command ids ``ID_BLOCK`` at a time (the checkpoint holds
the first id not reserved), so the taps of a step cost no disk write. A restarted process goes on from
there: active, at its step, with ids above every one sent before (ids skipped by a restart leave a hole,
which motor command does not mind; a command lost with the process is asked again by the controller's
``resume``).
"""

from __future__ import annotations

import logging
from typing import Any

from pydantic import Field

from modules.messages import Decision, MoveCommand, Purpose, StepControl
from tactile_mw.errors import ModuleError
from tactile_mw.module import Input, Module, ModuleConfig, Output, rpc_command
from tactile_mw.ports import COMMAND, Fifo

log = logging.getLogger("modules.action_generation")

#: Command ids reserved per checkpoint: the ids a restart skips at most, and one save per so many commands.
ID_BLOCK = 100


class ActionGenerationConfig(ModuleConfig):
    step_mm: float = Field(default=2.0, gt=0, description="length of one exploration step along the edge")
    turn_deg: float = Field(default=90.0, description="exploration direction relative to the perceived angle")
    explore: bool = Field(default=True, description="take exploration steps (off: edge detection only)")


class ActionGeneration(Module[ActionGenerationConfig]):
    """Turns decisions into movements; the owner of motor commands during an exploration."""

    config_model = ActionGenerationConfig
    default_name = "action_generation"
    runtime_params = ("step_mm",)

    default_connections = {"decisions": "active_perception/decision", "control": "controller/control"}
    decisions = Input(Decision, buffering=Fifo(64), handler="on_decision")
    control = Input(StepControl, buffering=Fifo(64), handler="on_control")
    moves = Output(MoveCommand, "moves", qos=COMMAND)

    def on_start(self) -> None:
        saved: dict[str, Any] = self.restored_state() or {}
        # Ids up to the ceiling may have been used by the previous process: start above them.
        self.next_id = int(saved.get("id_ceiling", 1))
        self.id_ceiling = self.next_id
        self.active = bool(saved.get("active", False))
        self.step = int(saved.get("step", 0))
        pending = saved.get("pending")
        self.pending: Decision | None = Decision.model_validate(pending) if pending else None
        controls: dict[str, Any] = saved.get("controls", {})
        self.controls: dict[int, StepControl] = {
            int(step): StepControl.model_validate(control) for step, control in controls.items()
        }
        if saved:
            log.info(
                "resuming the exploration (%s) at step %d; next command id %d",
                "active" if self.active else "inactive",
                self.step,
                self.next_id,
            )

    def _checkpoint(self) -> None:
        self.save_state(
            {
                "id_ceiling": self.id_ceiling,
                "active": self.active,
                "step": self.step,
                "pending": self.pending.model_dump(mode="json") if self.pending is not None else None,
                "controls": {str(step): c.model_dump(mode="json") for step, c in self.controls.items()},
            }
        )

    def _send(
        self, purpose: Purpose, distance_mm: float = 0.0, direction_deg: float = 0.0, **target: float
    ) -> None:
        command_id = self.next_id
        self.next_id += 1
        if command_id >= self.id_ceiling:
            # Reserved before it goes out: after a crash at any instant, this id is never used again.
            self.id_ceiling = command_id + ID_BLOCK
            self._checkpoint()
        self.moves.publish(
            MoveCommand(
                command_id=command_id,
                distance_mm=distance_mm,
                direction_deg=direction_deg,
                purpose=purpose,
                step=self.step,
                **target,
            )
        )

    @rpc_command("start", "start X_MM Y_MM: move there and tap, beginning the exploration")
    def start(self, x_mm: str, y_mm: str) -> dict[str, Any]:
        try:
            x, y = float(x_mm), float(y_mm)
        except ValueError:
            raise ModuleError(f"start needs two numbers (mm), got {x_mm!r} {y_mm!r}") from None
        self.active = True
        self.step = 0
        self.pending = None
        self.controls.clear()
        self._checkpoint()
        self._send("start", to_x_mm=x, to_y_mm=y)
        return {"command_id": self.next_id - 1}

    @rpc_command("resume", "after a stall: go on with a decided step, or tap again where the fingertip is")
    def resume(self) -> str:
        if not self.active:
            return "inactive"
        if self.pending is not None:
            self._proceed()
            return "waiting for the controller" if self.pending is not None else "explored"
        self._send("tap")
        return "tapped again"

    @rpc_command("halt", "send no more movements")
    def halt(self) -> bool:
        self.active = False
        self._checkpoint()
        return True

    @rpc_command("pending", "the decided step waiting for the controller's word, or null")
    def pending_decision(self) -> dict[str, Any] | None:
        return self.pending.model_dump(mode="json") if self.active and self.pending is not None else None

    def on_decision(self, decision: Decision) -> None:
        if not self.active:
            return
        if decision.kind == "reposition":
            self._send("reposition", decision.move_mm, decision.angle_deg)
        elif decision.kind == "tap_again":
            self._send("tap")
        else:
            self.pending = decision
            self._checkpoint()
            self._proceed()

    def on_control(self, control: StepControl) -> None:
        # The controller's word travels another path than the decision it answers: either may come first.
        if control.step < self.step:
            return  # a word re-sent after a stall, for a step already taken
        self.controls[control.step] = control
        self._proceed()  # a word lost with this process is re-sent by the controller: not checkpointed

    def _proceed(self) -> None:
        decision = self.pending
        if decision is None or decision.step not in self.controls:
            return
        control = self.controls.pop(decision.step)
        self.pending = None
        if not control.proceed or not self.config.explore:
            self.active = False
            self._checkpoint()
            return
        self.step = decision.step + 1
        self._checkpoint()
        self._send("explore", self.config.step_mm, decision.angle_deg + self.config.turn_deg)

    def status(self) -> dict[str, Any]:
        return {"active": self.active, "commands_sent": self.next_id - 1, "step": self.step}
