"""The drive-side CiA 402 power state machine (drivers.cia402.drive), without a bus.

The expected transitions are written out here from CiA 402-2 (IEC 61800-7-201), not
read from the table under test; the statusword and controlword codings are checked
against canopen's independent ``State402`` tables as well.
"""

from __future__ import annotations

import itertools

import pytest
from canopen.profiles.p402 import State402

from drivers.cia402 import drive
from drivers.cia402.drive import (
    POWER_ON,
    STATUSWORD,
    TRANSITIONS,
    Command,
    DriveEvent,
    IllegalDriveTransition,
    command_of,
    state_of,
    statusword,
    step,
)
from drivers.fence import AxisState as S

C = Command
E = DriveEvent

#: Every numbered transition of the standard: (number, from, trigger, to).
STANDARD: list[tuple[int, S, Command | DriveEvent, S]] = [
    (1, S.NOT_READY_TO_SWITCH_ON, E.SELF_TEST_PASSED, S.SWITCH_ON_DISABLED),
    (2, S.SWITCH_ON_DISABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (3, S.READY_TO_SWITCH_ON, C.SWITCH_ON, S.SWITCHED_ON),
    (4, S.SWITCHED_ON, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
    (5, S.OPERATION_ENABLED, C.DISABLE_OPERATION, S.SWITCHED_ON),
    (6, S.SWITCHED_ON, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (7, S.READY_TO_SWITCH_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (7, S.READY_TO_SWITCH_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),
    (8, S.OPERATION_ENABLED, C.SHUTDOWN, S.READY_TO_SWITCH_ON),
    (9, S.OPERATION_ENABLED, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (10, S.SWITCHED_ON, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    (10, S.SWITCHED_ON, C.QUICK_STOP, S.SWITCH_ON_DISABLED),
    (11, S.OPERATION_ENABLED, C.QUICK_STOP, S.QUICK_STOP_ACTIVE),
    (12, S.QUICK_STOP_ACTIVE, C.DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
    *[(13, s, E.FAULT, S.FAULT_REACTION_ACTIVE) for s in (
        S.NOT_READY_TO_SWITCH_ON, S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON,
        S.OPERATION_ENABLED, S.QUICK_STOP_ACTIVE)],
    (14, S.FAULT_REACTION_ACTIVE, E.FAULT_REACTION_DONE, S.FAULT),
    (15, S.FAULT, C.FAULT_RESET, S.SWITCH_ON_DISABLED),
    (16, S.QUICK_STOP_ACTIVE, C.ENABLE_OPERATION, S.OPERATION_ENABLED),
]

#: The command that keeps each state it is sent in (the master repeats it there).
HOLDS: list[tuple[S, Command]] = [
    (S.SWITCH_ON_DISABLED, C.DISABLE_VOLTAGE),
    (S.SWITCH_ON_DISABLED, C.QUICK_STOP),
    (S.READY_TO_SWITCH_ON, C.SHUTDOWN),
    (S.SWITCHED_ON, C.SWITCH_ON),
    (S.OPERATION_ENABLED, C.ENABLE_OPERATION),
    (S.QUICK_STOP_ACTIVE, C.QUICK_STOP),
]

TRIGGERS: list[Command | DriveEvent] = [*Command, *DriveEvent]


@pytest.mark.parametrize(("number", "source", "trigger", "target"), STANDARD,
                         ids=[f"{n}-{s.name}-{t.name}" for n, s, t, _ in STANDARD])
def test_every_transition_of_the_standard(number: int, source: S,
                                          trigger: Command | DriveEvent, target: S) -> None:
    """Each numbered transition of CiA 402-2 leads where the standard says."""
    assert step(source, trigger) is target


@pytest.mark.parametrize(("state", "command"), HOLDS, ids=[f"{s.name}-{c.name}" for s, c in HOLDS])
def test_the_command_of_a_state_holds_it(state: S, command: Command) -> None:
    """Repeating the command that keeps a state is accepted and changes nothing."""
    assert step(state, command) is state


def test_the_table_is_the_standard_and_the_holds_and_nothing_else() -> None:
    """Every accepted (state, trigger) is a numbered transition or a hold: no extra edges."""
    expected = {(s, t): to for _, s, t, to in STANDARD} | {(s, c): s for s, c in HOLDS}
    table = {(s, t): to for s, row in TRANSITIONS.items() for t, to in row.items()}
    assert table == expected
    assert set(TRANSITIONS) == set(S)


@pytest.mark.parametrize(("state", "trigger"), [
    (s, t) for s, t in itertools.product(S, TRIGGERS) if t not in TRANSITIONS[s]
], ids=lambda v: v.name)
def test_illegal_triggers_are_refused(state: S, trigger: Command | DriveEvent) -> None:
    """A trigger the state does not accept is refused, naming the state and its options."""
    with pytest.raises(IllegalDriveTransition) as caught:
        step(state, trigger)
    assert caught.value.state is state and caught.value.trigger is trigger
    assert state.value in str(caught.value) and trigger.name in str(caught.value)


@pytest.mark.parametrize(("state", "trigger"), [
    (S.SWITCH_ON_DISABLED, C.ENABLE_OPERATION),  # no jump past READY / SWITCHED ON
    (S.SWITCH_ON_DISABLED, C.SWITCH_ON),
    (S.READY_TO_SWITCH_ON, C.ENABLE_OPERATION),
    (S.QUICK_STOP_ACTIVE, C.SHUTDOWN),
    (S.QUICK_STOP_ACTIVE, C.SWITCH_ON),
    (S.FAULT, C.ENABLE_OPERATION),  # only a fault reset leaves FAULT
    (S.FAULT, C.SHUTDOWN),
    (S.FAULT, E.FAULT),
    (S.FAULT_REACTION_ACTIVE, C.FAULT_RESET),  # the reaction runs to its end first
    (S.FAULT_REACTION_ACTIVE, C.DISABLE_VOLTAGE),
    (S.NOT_READY_TO_SWITCH_ON, C.SHUTDOWN),  # no commands during the self-test
    (S.OPERATION_ENABLED, C.FAULT_RESET),
], ids=lambda v: v.name)
def test_named_illegal_commands(state: S, trigger: Command | DriveEvent) -> None:
    """The commands a drive must ignore in these states are not in the table."""
    with pytest.raises(IllegalDriveTransition):
        step(state, trigger)


def test_power_on_self_test_then_enable_sequence() -> None:
    """Power on -> self-test -> shutdown, switch on, enable operation ends OPERATION ENABLED."""
    assert POWER_ON is S.NOT_READY_TO_SWITCH_ON
    state = step(POWER_ON, E.SELF_TEST_PASSED)
    for command, expected in ((C.SHUTDOWN, S.READY_TO_SWITCH_ON),
                              (C.SWITCH_ON, S.SWITCHED_ON),
                              (C.ENABLE_OPERATION, S.OPERATION_ENABLED)):
        state = step(state, command)
        assert state is expected


def test_fault_from_operation_enabled_and_reset() -> None:
    """A fault runs its reaction into FAULT; a fault reset ends SWITCH ON DISABLED."""
    state = step(S.OPERATION_ENABLED, E.FAULT)
    assert state is S.FAULT_REACTION_ACTIVE
    state = step(state, E.FAULT_REACTION_DONE)
    assert state is S.FAULT
    assert step(state, C.FAULT_RESET) is S.SWITCH_ON_DISABLED


# -- controlword decoding --------------------------------------------------------------


def _by_coding(low: int) -> Command:
    """CiA 402-2's command coding of bits 0-3, written out bit by bit."""
    switch_on, enable_voltage, quick_stop, enable_op = ((low >> k) & 1 for k in range(4))
    if not enable_voltage:
        return C.DISABLE_VOLTAGE  # 0 x x 0 x
    if not quick_stop:
        return C.QUICK_STOP  # 0 x 0 1 x
    if not switch_on:
        return C.SHUTDOWN  # 0 x 1 1 0
    return C.ENABLE_OPERATION if enable_op else C.SWITCH_ON  # 0 1 1 1 1 / 0 0 1 1 1


@pytest.mark.parametrize("state", [s for s in S if s is not S.FAULT], ids=lambda s: s.name)
def test_controlword_bits_0_to_3_decide_outside_fault(state: S) -> None:
    """Outside FAULT the command is bits 0-3 whatever bit 7 and the mode bits say."""
    for low in range(16):
        for high in (0x00, 0x10, 0x70, 0x100):
            for previous in (0x00, 0x80):
                cw = low | high | 0x80
                assert command_of(state, cw, previous) is _by_coding(low), hex(cw)
                assert command_of(state, low | high, previous) is _by_coding(low)


def test_fault_reset_is_the_rising_edge_of_bit_7_in_fault() -> None:
    """In FAULT only a 0 -> 1 edge of bit 7 is a fault reset; a held bit 7 is not."""
    assert command_of(S.FAULT, 0x80, 0x00) is C.FAULT_RESET
    assert command_of(S.FAULT, 0x8F, 0x0F) is C.FAULT_RESET
    assert command_of(S.FAULT, 0x80, 0x80) is C.DISABLE_VOLTAGE  # no edge
    assert command_of(S.FAULT, 0x0F, 0x00) is C.ENABLE_OPERATION  # refused by step()
    with pytest.raises(IllegalDriveTransition):
        step(S.FAULT, command_of(S.FAULT, 0x80, 0x80))


def test_command_values_are_the_controlwords_a_master_sends() -> None:
    """Each command's value decodes to itself and matches canopen's State402 codes."""
    for command in (C.SHUTDOWN, C.SWITCH_ON, C.ENABLE_OPERATION, C.DISABLE_VOLTAGE,
                    C.QUICK_STOP):
        assert command_of(S.SWITCH_ON_DISABLED, command.value, 0) is command
    assert command_of(S.FAULT, C.FAULT_RESET.value, 0) is C.FAULT_RESET
    assert C.DISABLE_OPERATION is C.SWITCH_ON  # one coding, two names (transitions 3, 5)
    assert (C.SHUTDOWN.value, C.SWITCH_ON.value, C.ENABLE_OPERATION.value,
            C.DISABLE_VOLTAGE.value, C.QUICK_STOP.value) == (
        State402.CW_SHUTDOWN, State402.CW_SWITCH_ON, State402.CW_OPERATION_ENABLED,
        State402.CW_DISABLE_VOLTAGE, State402.CW_QUICK_STOP)


# -- statusword ------------------------------------------------------------------------


def test_statusword_codings_are_canopens() -> None:
    """The (mask, bits) of every state agree with canopen's State402.SW_MASK."""
    assert {s.value: coding for s, coding in STATUSWORD.items()} == State402.SW_MASK


@pytest.mark.parametrize("state", list(S), ids=lambda s: s.name)
def test_statusword_round_trips_with_the_mode_bits(state: S) -> None:
    """A drive's statusword decodes to its state, whatever the other bits say."""
    sw = statusword(state)
    assert state_of(sw) is state
    for extra in (drive.SW_REMOTE, drive.SW_TARGET_REACHED, drive.SW_BIT12, drive.SW_BIT13,
                  drive.SW_REMOTE | drive.SW_TARGET_REACHED | drive.SW_BIT12):
        assert state_of(sw | extra) is state


def test_voltage_enabled_exactly_where_the_drive_is_powered() -> None:
    """Statusword bit 4 is set in READY, SWITCHED ON, OPERATION ENABLED and QUICK STOP."""
    powered = {s for s in S if statusword(s) & drive.SW_VOLTAGE_ENABLED}
    assert powered == {S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED,
                       S.QUICK_STOP_ACTIVE}
    assert statusword(S.OPERATION_ENABLED) == 0x0037
    assert statusword(S.SWITCH_ON_DISABLED) == 0x0040
    assert statusword(S.FAULT) == 0x0008
