"""The hook implementations rpo finds through this package's ``rpo`` entry point."""

from rpo_framework import hookimpl

from .lift_turn import LiftTurn
from .preconditions import LowObject


@hookimpl
def rpo_register_skills():
    return [LiftTurn]


@hookimpl
def rpo_register_preconditions():
    return [LowObject]
