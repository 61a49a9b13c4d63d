"""The CiA 402 drive state machine (IEC 61800-7-201): statusword patterns and controlword
commands, shared by the driver and the simulated drive."""

from __future__ import annotations

NOT_READY, SWITCH_ON_DISABLED, READY, SWITCHED_ON = ("NOT READY TO SWITCH ON", "SWITCH ON DISABLED",
                                                    "READY TO SWITCH ON", "SWITCHED ON")
OPERATION_ENABLED, QUICK_STOP, FAULT_REACTION, FAULT = ("OPERATION ENABLED", "QUICK STOP ACTIVE",
                                                        "FAULT REACTION ACTIVE", "FAULT")
# statusword bits 0-6 of each state, as a drive reports it (voltage enabled, bit 4, set)
STATUS = {NOT_READY: 0x0000, SWITCH_ON_DISABLED: 0x0040, READY: 0x0031, SWITCHED_ON: 0x0033,
          OPERATION_ENABLED: 0x0037, QUICK_STOP: 0x0017, FAULT_REACTION: 0x001F, FAULT: 0x0018}
# controlword commands
SHUTDOWN, SWITCH_ON, ENABLE_OPERATION, DISABLE_VOLTAGE, QUICK_STOP_CMD, FAULT_RESET = (
    0x0006, 0x0007, 0x000F, 0x0000, 0x0002, 0x0080)
CONTROL = {"shutdown": SHUTDOWN, "switch on": SWITCH_ON, "enable operation": ENABLE_OPERATION,
           "disable voltage": DISABLE_VOLTAGE, "fault reset": FAULT_RESET}


def decode_status(word: int) -> str:
    """The state a statusword reports (its masks per CiA 402)."""
    if word & 0x4F == 0x00:
        return NOT_READY
    if word & 0x4F == 0x40:
        return SWITCH_ON_DISABLED
    if word & 0x4F == 0x0F:
        return FAULT_REACTION
    if word & 0x4F == 0x08:
        return FAULT
    return {0x21: READY, 0x23: SWITCHED_ON, 0x27: OPERATION_ENABLED, 0x07: QUICK_STOP}.get(word & 0x6F, NOT_READY)


def next_state(state: str, word: int) -> str:
    """The transition a drive makes on controlword ``word`` from ``state``."""
    if state == FAULT:
        return SWITCH_ON_DISABLED if word & FAULT_RESET else FAULT
    if word & 0x0002 == 0:  # disable voltage (bit 1 clear)
        return SWITCH_ON_DISABLED
    if word & 0x0004 == 0:  # quick stop (bit 2 clear)
        return QUICK_STOP if state == OPERATION_ENABLED else SWITCH_ON_DISABLED
    cmd = word & 0x0F
    if cmd in (0x06, 0x0E):  # shutdown
        return READY if state in (SWITCH_ON_DISABLED, READY, SWITCHED_ON, OPERATION_ENABLED) else state
    if cmd == 0x07:  # switch on (or disable operation)
        return SWITCHED_ON if state in (READY, SWITCHED_ON, OPERATION_ENABLED) else state
    if cmd == 0x0F:  # enable operation (switch on + enable operation from READY, as drives allow)
        return OPERATION_ENABLED if state in (READY, SWITCHED_ON, OPERATION_ENABLED) else state
    return state
