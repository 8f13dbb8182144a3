"""The CiA 402 power state machine: statusword 0x6041 values, controlword 0x6040 commands, transitions.

States (statusword mask -> value, as CiA 402 and python ``canopen``'s ``BaseNode402`` read them):
SWITCH ON DISABLED (0x4F -> 0x40), READY TO SWITCH ON (0x6F -> 0x21), SWITCHED ON (0x6F -> 0x23),
OPERATION ENABLED (0x6F -> 0x27), QUICK STOP ACTIVE (0x6F -> 0x07), FAULT REACTION ACTIVE
(0x4F -> 0x0F), FAULT (0x4F -> 0x08).
Commands (controlword): shutdown 0x06, switch on 0x07, enable operation 0x0F, disable voltage 0x00,
quick stop 0x02 (bit 2 clear), fault reset = a rising edge of bit 7 (0x80). The commanded torque is
produced only in OPERATION ENABLED; QUICK STOP ACTIVE and FAULT REACTION ACTIVE are the drive's own
stop reactions (``emulated_cia402``), left by the drive itself or, from QUICK STOP ACTIVE, by disable
voltage or enable operation (the drive decides whether its quick stop option code allows the latter).
"""

from __future__ import annotations

SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
READY_TO_SWITCH_ON = "READY TO SWITCH ON"
SWITCHED_ON = "SWITCHED ON"
OPERATION_ENABLED = "OPERATION ENABLED"
QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
FAULT = "FAULT"

STATUSWORD = {SWITCH_ON_DISABLED: 0x0040, READY_TO_SWITCH_ON: 0x0021, SWITCHED_ON: 0x0023,
              OPERATION_ENABLED: 0x0027, QUICK_STOP_ACTIVE: 0x0007, FAULT_REACTION_ACTIVE: 0x000F, FAULT: 0x0008}
"""The statusword of each state (bit 9 remote and bit 4 voltage enabled are added by ``statusword``)."""
_MASKS = ((0x4F, 0x40, SWITCH_ON_DISABLED), (0x6F, 0x21, READY_TO_SWITCH_ON), (0x6F, 0x23, SWITCHED_ON),
          (0x6F, 0x27, OPERATION_ENABLED), (0x6F, 0x07, QUICK_STOP_ACTIVE), (0x4F, 0x0F, FAULT_REACTION_ACTIVE),
          (0x4F, 0x08, FAULT))
STATUSWORD_REMOTE = 0x0200
STATUSWORD_VOLTAGE_ENABLED = 0x0010

CW_SHUTDOWN = 0x06
CW_SWITCH_ON = 0x07
CW_ENABLE_OPERATION = 0x0F
CW_DISABLE_VOLTAGE = 0x00
CW_QUICK_STOP = 0x02
CW_FAULT_RESET = 0x80

MODE_CYCLIC_SYNCHRONOUS_TORQUE = 10


def statusword(state: str) -> int:
    """The statusword a drive in ``state`` reports (remote bit set; voltage enabled when switched on)."""
    word = STATUSWORD[state] | STATUSWORD_REMOTE
    if state in (SWITCHED_ON, OPERATION_ENABLED, QUICK_STOP_ACTIVE, FAULT_REACTION_ACTIVE):
        word |= STATUSWORD_VOLTAGE_ENABLED
    return word


def state_of(word: int) -> str | None:
    """The state a statusword reports (None: not ready to switch on or not a state)."""
    for mask, value, state in _MASKS:
        if word & mask == value:
            return state
    return None


def next_state(state: str, controlword: int, previous_controlword: int) -> str:
    """The drive's state after ``controlword`` (``previous_controlword`` for the fault-reset edge)."""
    if state == FAULT_REACTION_ACTIVE:  # the drive's own reaction: no command leaves it
        return state
    if state == FAULT:
        rising = controlword & CW_FAULT_RESET and not previous_controlword & CW_FAULT_RESET
        return SWITCH_ON_DISABLED if rising else FAULT
    if controlword & CW_FAULT_RESET:
        return state
    if not controlword & 0x02:  # disable voltage
        return SWITCH_ON_DISABLED
    if not controlword & 0x04:  # quick stop
        return QUICK_STOP_ACTIVE if state in (OPERATION_ENABLED, QUICK_STOP_ACTIVE) else SWITCH_ON_DISABLED
    if state == QUICK_STOP_ACTIVE:
        return OPERATION_ENABLED if controlword & 0x0F == CW_ENABLE_OPERATION else state
    command = controlword & 0x0F
    if command in (CW_SHUTDOWN, CW_SHUTDOWN | 0x08):
        return READY_TO_SWITCH_ON
    if command == CW_SWITCH_ON:
        return SWITCHED_ON if state in (READY_TO_SWITCH_ON, SWITCHED_ON, OPERATION_ENABLED) else state
    if command == CW_ENABLE_OPERATION:
        if state in (SWITCHED_ON, OPERATION_ENABLED):
            return OPERATION_ENABLED
        return SWITCHED_ON if state == READY_TO_SWITCH_ON else state
    return state


def command_towards_operation(state: str | None) -> int | None:
    """The controlword a master sends to move a drive in ``state`` one step towards OPERATION ENABLED
    (None: already there, or a state no command leaves)."""
    return {FAULT: CW_FAULT_RESET, SWITCH_ON_DISABLED: CW_SHUTDOWN, READY_TO_SWITCH_ON: CW_SWITCH_ON,
            SWITCHED_ON: CW_ENABLE_OPERATION, QUICK_STOP_ACTIVE: CW_ENABLE_OPERATION}.get(state)
