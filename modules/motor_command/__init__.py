"""Motor command module: ``tmw run motor_command``."""

from modules.motor_command.module import MotorCommand, MotorCommandConfig

__all__ = ["MotorCommand", "MotorCommandConfig"]
