"""The DBC of a component's layout (written with cantools, read back strictly)."""

from __future__ import annotations

from pathlib import Path

from ..common import BridgeError
from .frames import CONTROL_OFF, IN_OFF, OUT_OFF, CanLayout, SignalSpec, _spec, signal_name

# --- DBC -------------------------------------------------------------------------------------


def layout_to_dbc(layout: CanLayout, node: str, cycle_time_ms: int | None = None):
    """A cantools database of the layout (node = the served component, ECU = the master)."""
    from cantools.database import Database
    from cantools.database.can import Message, Node, Signal
    from cantools.database.conversion import BaseConversion

    node_name = signal_name(node) or "node"

    def signals(specs, j):
        out = []
        for k, start in ((2 * j, 0), (2 * j + 1, 28)):
            if k < len(specs):
                s = specs[k]
                out.append(Signal(s.signal, start, 28, "little_endian", True,
                                  conversion=BaseConversion.factory(scale=s.scale, offset=0.0),
                                  minimum=-s.limit, maximum=s.limit, unit=s.unit or None,
                                  comment=f"FMU variable {s.variable}"))
        out.append(Signal(f"counter_{j}", 56, 8, "little_endian", False, minimum=0, maximum=255,
                          comment="frame counter: exchange number mod 256"))
        return out

    msgs = []
    for j in range((len(layout.inputs) + 1) // 2):
        msgs.append(Message(layout.base_id + IN_OFF + j, f"{node_name}_in_{j}", 8, signals(layout.inputs, j),
                            senders=["master"], cycle_time=cycle_time_ms, comment="inputs to the node"))
    for j in range((len(layout.outputs) + 1) // 2):
        msgs.append(Message(layout.base_id + OUT_OFF + j, f"{node_name}_out_{j}", 8, signals(layout.outputs, j),
                            senders=[node_name], cycle_time=cycle_time_ms, comment="outputs of the node"))
    if layout.flags:
        msgs.append(Message(layout.flags_id, f"{node_name}_flags", 8,
                            [Signal(s.signal, i, 1, "little_endian", False, minimum=0, maximum=1,
                                    comment=f"FMU variable {s.variable}") for i, s in enumerate(layout.flags)],
                            senders=[node_name]))
    msgs.append(Message(layout.control_id, f"{node_name}_control", 8, [
        Signal("command", 0, 8, minimum=1, maximum=5,
               comment="1 reset, 2 evaluate, 3 step, 4 terminate, 5 evaluate then step (answer before the step)"),
        Signal("counter", 8, 8, minimum=0, maximum=255, comment="exchange number mod 256"),
        Signal("step", 16, 32, minimum=0, maximum=2 ** 32 - 1),
        Signal("dt", 48, 16, conversion=BaseConversion.factory(scale=1e-4, offset=0.0), minimum=0, maximum=6.5535,
               unit="s")], senders=["master"]))
    msgs.append(Message(layout.status_id, f"{node_name}_status", 8, [
        Signal("status", 0, 8, minimum=0, maximum=1, comment="0 ok, 1 error"),
        Signal("counter", 8, 8, minimum=0, maximum=255),
        Signal("step", 16, 32, minimum=0, maximum=2 ** 32 - 1)], senders=[node_name]))
    return Database(messages=msgs, nodes=[Node("master"), Node(node_name)])


def write_dbc(layout: CanLayout, node: str, path) -> Path:
    import cantools

    path = Path(path)
    cantools.database.dump_file(layout_to_dbc(layout, node), str(path))
    return path


def layout_from_dbc(path, variables: dict) -> CanLayout:
    """Read a layout back from a DBC written by :func:`write_dbc` (users may edit ids)."""
    import cantools

    db = cantools.database.load_file(str(path), strict=True)
    ins, outs, base = [], [], None
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        for s in m.signals:
            if s.comment and s.comment.startswith("FMU variable "):
                var = s.comment[len("FMU variable "):]
                if var not in variables:
                    raise BridgeError(f"{path}: signal {s.name} names unknown variable {var!r}")
                spec = SignalSpec(var, s.name, s.unit or "", s.scale, s.maximum)
                if "_in_" in m.name:
                    ins.append(spec)
                elif "_out_" in m.name:
                    outs.append(spec)
        if m.name.endswith("_control"):
            base = m.frame_id - CONTROL_OFF
    if base is None:
        raise BridgeError(f"{path}: no *_control message")
    flags = [s for n, v in variables.items() if v.causality == "output" and v.type == "Boolean"
             for s in [_spec(v)]]
    return CanLayout(base, ins, outs, flags)
