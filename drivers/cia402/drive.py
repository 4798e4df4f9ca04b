"""The CiA 402 power state machine as the drive sees it: a table and a pure step.

Everything that decides the drive's power state lives here (h11's ``_state.py``
style): the states (:class:`~drivers.fence.AxisState`, the statusword 0x6041 names),
what moves the drive between them (:class:`Command`, decoded from the controlword
0x6040, and :class:`DriveEvent`, raised inside the drive), the transition table
:data:`TRANSITIONS` (commented with the numbers CiA 402-2, IEC 61800-7-201, gives
them), and the statusword bits of each state. :func:`step` applies one trigger and raises
:class:`IllegalDriveTransition` when the state does not accept it, leaving nothing
changed. The emulator (:mod:`drivers.cia402.emulator`) does the motion and the bus
and feeds triggers in; the ``canopen`` backends decode the statusword with
:func:`state_of`.

The transitions of CiA 402-2 (the standard's numbers)::

     0  power on                      -> NOT READY TO SWITCH ON
     1  NOT READY TO SWITCH ON        -> SWITCH ON DISABLED     self-test passed
     2  SWITCH ON DISABLED            -> READY TO SWITCH ON     shutdown
     3  READY TO SWITCH ON            -> SWITCHED ON            switch on
     4  SWITCHED ON                   -> OPERATION ENABLED      enable operation
     5  OPERATION ENABLED             -> SWITCHED ON            disable operation
     6  SWITCHED ON                   -> READY TO SWITCH ON     shutdown
     7  READY TO SWITCH ON            -> SWITCH ON DISABLED     disable voltage, quick stop
     8  OPERATION ENABLED             -> READY TO SWITCH ON     shutdown
     9  OPERATION ENABLED             -> SWITCH ON DISABLED     disable voltage
    10  SWITCHED ON                   -> SWITCH ON DISABLED     disable voltage, quick stop
    11  OPERATION ENABLED             -> QUICK STOP ACTIVE      quick stop
    12  QUICK STOP ACTIVE             -> SWITCH ON DISABLED     disable voltage
    13  any but the two fault states  -> FAULT REACTION ACTIVE  a fault
    14  FAULT REACTION ACTIVE         -> FAULT                  fault reaction done
    15  FAULT                         -> SWITCH ON DISABLED     fault reset
    16  QUICK STOP ACTIVE             -> OPERATION ENABLED      enable operation

Controlword coding (bits 7, 3, 2, 1, 0; ``x``: either):

=================  ==========  =============================================
command            bits        transitions
=================  ==========  =============================================
shutdown           0 x 1 1 0   2, 6, 8
switch on          0 0 1 1 1   3; the same coding is *disable operation*, 5
enable operation   0 1 1 1 1   4, 16
disable voltage    0 x x 0 x   7, 9, 10, 12
quick stop         0 x 0 1 x   7, 10, 11
fault reset        rising 7    15
=================  ==========  =============================================

Outside FAULT the drive ignores bit 7 and obeys bits 0-3; in FAULT only the rising
edge of bit 7 counts (:func:`command_of`). A state also accepts the command that
holds it (``OPERATION ENABLED`` + enable operation is where the modes of operation
run): those are the self-loops of the table, no transition.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping
from types import MappingProxyType
from typing import Final

from drivers.fence import AxisState

__all__ = [
    "CW_CHANGE_IMMEDIATELY",
    "CW_FAULT_RESET",
    "CW_HALT",
    "CW_NEW_SETPOINT",
    "CW_RELATIVE",
    "MODE_HOMING",
    "MODE_PP",
    "MODE_PV",
    "POWER_ON",
    "STATUSWORD",
    "SW_BIT12",
    "SW_BIT13",
    "SW_REMOTE",
    "SW_TARGET_REACHED",
    "SW_VOLTAGE_ENABLED",
    "TRANSITIONS",
    "Command",
    "DriveEvent",
    "IllegalDriveTransition",
    "command_of",
    "state_of",
    "statusword",
    "step",
]

S = AxisState

# -- controlword 0x6040 bits beyond the command (operation-mode specific) -----------------
CW_NEW_SETPOINT: Final = 1 << 4  # pp: new set-point; homing: start homing
CW_CHANGE_IMMEDIATELY: Final = 1 << 5  # pp: change set immediately
CW_RELATIVE: Final = 1 << 6  # pp: target is relative
CW_FAULT_RESET: Final = 1 << 7
CW_HALT: Final = 1 << 8

# -- statusword 0x6041 bits beyond the state -----------------------------------------------
SW_VOLTAGE_ENABLED: Final = 1 << 4
SW_REMOTE: Final = 1 << 9
SW_TARGET_REACHED: Final = 1 << 10  # pp: target reached; pv: velocity reached
SW_BIT12: Final = 1 << 12  # pp: set-point acknowledge; homing: attained; pv: speed zero
SW_BIT13: Final = 1 << 13  # pp: following error; homing: homing error

# -- modes of operation 0x6060 / 0x6061 ------------------------------------------------------
MODE_PP: Final = 1  # profile position
MODE_PV: Final = 3  # profile velocity
MODE_HOMING: Final = 6


class Command(enum.Enum):
    """A controlword command; the value is the controlword a master sends for it."""

    SHUTDOWN = 0x06
    SWITCH_ON = 0x07
    #: The coding of *switch on*, read as *disable operation* in OPERATION ENABLED.
    DISABLE_OPERATION = 0x07
    ENABLE_OPERATION = 0x0F
    DISABLE_VOLTAGE = 0x00
    QUICK_STOP = 0x02
    #: The rising edge of bit 7 (bits 0-3: disable voltage, as a master sends it).
    FAULT_RESET = 0x80


class DriveEvent(enum.Enum):
    """What happens inside the drive, not commanded over the bus."""

    SELF_TEST_PASSED = "self-test passed"  # transition 1
    FAULT = "fault"  # transition 13
    FAULT_REACTION_DONE = "fault reaction done"  # transition 14


Trigger = Command | DriveEvent

#: The state the drive is in when it powers up (transition 0).
POWER_ON: Final = S.NOT_READY_TO_SWITCH_ON

_FAULT: Mapping[Trigger, AxisState] = {DriveEvent.FAULT: S.FAULT_REACTION_ACTIVE}  # 13

#: ``{state: {trigger: next state}}``; a trigger missing from a state is refused.
TRANSITIONS: Final[Mapping[AxisState, Mapping[Trigger, AxisState]]] = MappingProxyType({
    S.NOT_READY_TO_SWITCH_ON: {
        DriveEvent.SELF_TEST_PASSED: S.SWITCH_ON_DISABLED,  # 1
        **_FAULT,
    },
    S.SWITCH_ON_DISABLED: {
        Command.SHUTDOWN: S.READY_TO_SWITCH_ON,  # 2
        Command.DISABLE_VOLTAGE: S.SWITCH_ON_DISABLED,  # holds
        Command.QUICK_STOP: S.SWITCH_ON_DISABLED,  # holds
        **_FAULT,
    },
    S.READY_TO_SWITCH_ON: {
        Command.SWITCH_ON: S.SWITCHED_ON,  # 3
        Command.DISABLE_VOLTAGE: S.SWITCH_ON_DISABLED,  # 7
        Command.QUICK_STOP: S.SWITCH_ON_DISABLED,  # 7
        Command.SHUTDOWN: S.READY_TO_SWITCH_ON,  # holds
        **_FAULT,
    },
    S.SWITCHED_ON: {
        Command.ENABLE_OPERATION: S.OPERATION_ENABLED,  # 4
        Command.SHUTDOWN: S.READY_TO_SWITCH_ON,  # 6
        Command.DISABLE_VOLTAGE: S.SWITCH_ON_DISABLED,  # 10
        Command.QUICK_STOP: S.SWITCH_ON_DISABLED,  # 10
        Command.SWITCH_ON: S.SWITCHED_ON,  # holds
        **_FAULT,
    },
    S.OPERATION_ENABLED: {
        Command.DISABLE_OPERATION: S.SWITCHED_ON,  # 5
        Command.SHUTDOWN: S.READY_TO_SWITCH_ON,  # 8
        Command.DISABLE_VOLTAGE: S.SWITCH_ON_DISABLED,  # 9
        Command.QUICK_STOP: S.QUICK_STOP_ACTIVE,  # 11
        Command.ENABLE_OPERATION: S.OPERATION_ENABLED,  # holds: the modes of operation run
        **_FAULT,
    },
    S.QUICK_STOP_ACTIVE: {
        Command.DISABLE_VOLTAGE: S.SWITCH_ON_DISABLED,  # 12
        Command.ENABLE_OPERATION: S.OPERATION_ENABLED,  # 16
        Command.QUICK_STOP: S.QUICK_STOP_ACTIVE,  # holds
        **_FAULT,
    },
    S.FAULT_REACTION_ACTIVE: {
        DriveEvent.FAULT_REACTION_DONE: S.FAULT,  # 14
    },
    S.FAULT: {
        Command.FAULT_RESET: S.SWITCH_ON_DISABLED,  # 15
    },
})

#: Statusword of each state: ``(mask, bits)`` over bits 0-3, 5 and 6.
STATUSWORD: Final[Mapping[AxisState, tuple[int, int]]] = MappingProxyType({
    S.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),
    S.SWITCH_ON_DISABLED: (0x4F, 0x40),
    S.READY_TO_SWITCH_ON: (0x6F, 0x21),
    S.SWITCHED_ON: (0x6F, 0x23),
    S.OPERATION_ENABLED: (0x6F, 0x27),
    S.QUICK_STOP_ACTIVE: (0x6F, 0x07),
    S.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),
    S.FAULT: (0x4F, 0x08),
})

#: States in which the drive reports voltage enabled (statusword bit 4).
_POWERED = frozenset({S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED,
                      S.QUICK_STOP_ACTIVE})


class IllegalDriveTransition(ValueError):
    """The drive's state does not accept the trigger (a real drive ignores it)."""

    def __init__(self, state: AxisState, trigger: Trigger) -> None:
        allowed = ", ".join(t.name for t in TRANSITIONS[state]) or "nothing"
        super().__init__(f"{trigger.name} is not accepted in {state.value} "
                         f"(it accepts {allowed})")
        self.state = state
        self.trigger = trigger


def step(state: AxisState, trigger: Trigger) -> AxisState:
    """The state after ``trigger``; the same state for a command that holds it.

    Raises
    ------
    IllegalDriveTransition
        ``state`` does not accept ``trigger``.
    """
    try:
        return TRANSITIONS[state][trigger]
    except KeyError:
        raise IllegalDriveTransition(state, trigger) from None


def command_of(state: AxisState, controlword: int, previous: int) -> Command:
    """The command a drive in ``state`` reads from ``controlword`` (``previous``: the last one).

    In FAULT a rising edge of bit 7 is a fault reset; everywhere else bits 0-3 decide.
    """
    if (state is S.FAULT and controlword & CW_FAULT_RESET
            and not previous & CW_FAULT_RESET):
        return Command.FAULT_RESET
    if not controlword & 0x02:
        return Command.DISABLE_VOLTAGE
    if not controlword & 0x04:
        return Command.QUICK_STOP
    if not controlword & 0x01:
        return Command.SHUTDOWN
    if controlword & 0x08:
        return Command.ENABLE_OPERATION
    return Command.SWITCH_ON


def statusword(state: AxisState) -> int:
    """The statusword bits a drive in ``state`` reports (state coding and voltage enabled)."""
    bits = STATUSWORD[state][1]
    return bits | SW_VOLTAGE_ENABLED if state in _POWERED else bits


def state_of(statusword: int) -> AxisState:
    """The state a statusword reports."""
    for state, (mask, bits) in STATUSWORD.items():
        if statusword & mask == bits:
            return state
    return S.NOT_READY_TO_SWITCH_ON
