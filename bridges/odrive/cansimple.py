"""ODrive CANSimple, encoded and decoded through ODrive's own DBC (the ``odrive-can`` package
ships it for firmware 0.6.10 and 0.5.6) with cantools: no hand packing.

CAN id = node_id << 5 | command. The DBC names its messages ``Axis<n>_<Command>`` for nodes
0-7; a command's layout is the same for every node, so nodes up to 63 use the layout of
``Axis0_<Command>`` with their own id. Decoding is strict: a frame whose length is not the
message's is an error (cantools: "Wrong data size").
"""

from __future__ import annotations

import functools
from importlib import resources

import can
import cantools

FIRMWARES = ("0.6.10", "0.5.6")

# the commands this project uses (CANSimple command ids are the DBC's Axis0 frame ids)
HEARTBEAT, SET_AXIS_STATE, GET_ENCODER_ESTIMATES = "Heartbeat", "Set_Axis_State", "Get_Encoder_Estimates"
SET_CONTROLLER_MODE, SET_INPUT_TORQUE, CLEAR_ERRORS = "Set_Controller_Mode", "Set_Input_Torque", "Clear_Errors"
GET_VERSION, RX_SDO, TX_SDO = "Get_Version", "RxSdo", "TxSdo"  # firmware 0.6 only
USED = (HEARTBEAT, SET_AXIS_STATE, GET_ENCODER_ESTIMATES, SET_CONTROLLER_MODE, SET_INPUT_TORQUE, CLEAR_ERRORS)

# values of the DBC's choices (Axis_State, Control_Mode, Input_Mode)
IDLE, CLOSED_LOOP = 1, 8
TORQUE_CONTROL, PASSTHROUGH = 1, 1


class CanSimpleError(ValueError):
    """A frame that ODrive's DBC does not decode (wrong length, unknown command)."""


@functools.cache
def database(firmware: str = "0.6.10") -> cantools.database.can.Database:
    """ODrive's CANSimple DBC for ``firmware`` (one of :data:`FIRMWARES`)."""
    if firmware not in FIRMWARES:
        raise ValueError(f"ODrive firmware: expected one of {', '.join(FIRMWARES)}, got {firmware!r}")
    text = resources.files("odrive_can").joinpath(f"dbc/odrive-cansimple-{firmware}.dbc").read_text()
    return cantools.database.load_string(text, database_format="dbc", strict=True)


class CanSimple:
    """Encoder/decoder of CANSimple frames of one firmware's DBC."""

    def __init__(self, firmware: str = "0.6.10"):
        self.firmware = firmware
        db = database(firmware)
        self.by_name = {m.name[len("Axis0_"):]: m for m in db.messages if m.name.startswith("Axis0_")}
        self.by_cmd = {m.frame_id: name for name, m in self.by_name.items()}

    def has(self, command: str) -> bool:
        return command in self.by_name

    def cmd(self, command: str) -> int:
        return self.by_name[command].frame_id

    def encode(self, node: int, command: str, remote: bool = False, **signals) -> can.Message:
        """The frame of ``command`` to or from ``node`` with ``signals`` (physical values; an
        RTR request when ``remote``)."""
        m = self.by_name[command]
        arb = (node << 5) | m.frame_id
        if remote:
            return can.Message(arbitration_id=arb, is_remote_frame=True, dlc=m.length, is_extended_id=False)
        values = {sig.name: 0 for sig in m.signals}  # the signals not given are zero
        values.update(signals)
        data = m.encode(values, scaling=True, strict=True) if m.signals else b""
        return can.Message(arbitration_id=arb, data=data, is_extended_id=False)

    def decode(self, msg: can.Message) -> tuple[int, str, dict]:
        """(node, command, signals) of a frame; :class:`CanSimpleError` if the DBC does not
        decode it. A remote (RTR) frame decodes to no signals."""
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        name = self.by_cmd.get(cmd)
        if name is None or msg.is_extended_id:
            raise CanSimpleError(f"id 0x{msg.arbitration_id:x}: no CANSimple command {cmd} in ODrive's "
                                 f"{self.firmware} DBC")
        if msg.is_remote_frame:
            return node, name, {}
        m, data = self.by_name[name], bytes(msg.data)
        if len(data) != m.length:
            raise CanSimpleError(f"{name} from node {node}: {len(data)} data bytes, ODrive's {self.firmware} DBC "
                                 f"says {m.length}")
        try:
            return node, name, m.decode(data, decode_choices=False, allow_truncated=False, allow_excess=False)
        except Exception as exc:
            raise CanSimpleError(f"{name} from node {node}: {exc}") from None

    def state_name(self, state: int) -> str:
        sig = self.by_name[HEARTBEAT].get_signal_by_name("Axis_State")
        return str(sig.choices.get(state, state)) if sig.choices else str(state)

    def error_bit(self, name: str) -> int:
        """The Axis_Error bit the DBC names ``name`` (its value differs between firmwares)."""
        sig = self.by_name[HEARTBEAT].get_signal_by_name("Axis_Error")
        return next(k for k, v in sig.choices.items() if str(v) == name)

    def error_names(self, error: int) -> str:
        """The names of the bits set in an ODrive axis error (Heartbeat Axis_Error)."""
        sig = self.by_name[HEARTBEAT].get_signal_by_name("Axis_Error")
        named = [(k, str(v)) for k, v in (sig.choices or {}).items() if k and error & k == k]
        rest = error & ~sum({k for k, _ in named})
        names = [n for _, n in named] + ([f"unnamed bits 0x{rest:x}"] if rest else [])
        return f"0x{error:x} ({'|'.join(names)})" if error else "NONE"
