"""The DBC of a component's layout (written with cantools, read back strictly)."""

from __future__ import annotations

from pathlib import Path

from ..common import BridgeError
from .frames import CONTROL_OFF, IN_OFF, OUT_OFF, CanLayout, SignalSpec, _spec, signal_name

# --- DBC -------------------------------------------------------------------------------------


def layout_to_dbc(layout: CanLayout, node: str, cycle_time_ms: int | None = None):
    """A cantools database of the layout (node = the served component, ECU = the master).

    Signal names are unique in the whole database (ARXML and most CAN tools require it):
    the exchange counters and the CONTROL/STATUS fields carry their message's name.
    ``cycle_time_ms``: the period of the frames a free-running node sends and reads (its
    ``--rate``); lockstep frames are event-driven (no cycle time)."""
    from cantools.database import Database
    from cantools.database.can import Message, Node, Signal
    from cantools.database.conversion import BaseConversion

    node_name = signal_name(node) or "node"

    def signals(specs, j, msg):
        out = []
        for k, start in ((2 * j, 0), (2 * j + 1, 28)):
            if k < len(specs):
                s = specs[k]
                out.append(Signal(s.signal, start, 28, "little_endian", True,
                                  conversion=BaseConversion.factory(scale=s.scale, offset=0.0),
                                  minimum=-s.limit, maximum=s.limit, unit=s.unit or None,
                                  comment=f"FMU variable {s.variable}"))
        out.append(Signal(f"{msg}_counter", 56, 8, "little_endian", False, minimum=0, maximum=255,
                          comment="frame counter: exchange number mod 256"))
        return out

    msgs = []
    for j in range((len(layout.inputs) + 1) // 2):
        msgs.append(Message(layout.base_id + IN_OFF + j, f"{node_name}_in_{j}", 8,
                            signals(layout.inputs, j, f"{node_name}_in_{j}"),
                            senders=["master"], cycle_time=cycle_time_ms, comment="inputs to the node"))
    for j in range((len(layout.outputs) + 1) // 2):
        msgs.append(Message(layout.base_id + OUT_OFF + j, f"{node_name}_out_{j}", 8,
                            signals(layout.outputs, j, f"{node_name}_out_{j}"),
                            senders=[node_name], cycle_time=cycle_time_ms, comment="outputs of the node"))
    if layout.flags:
        msgs.append(Message(layout.flags_id, f"{node_name}_flags", 8,
                            [Signal(s.signal, i, 1, "little_endian", False, minimum=0, maximum=1,
                                    comment=f"FMU variable {s.variable}") for i, s in enumerate(layout.flags)],
                            senders=[node_name], cycle_time=cycle_time_ms))
    ctl, st = f"{node_name}_control", f"{node_name}_status"
    msgs.append(Message(layout.control_id, ctl, 8, [
        Signal(f"{ctl}_command", 0, 8, minimum=1, maximum=5,
               comment="1 reset, 2 evaluate, 3 step, 4 terminate, 5 evaluate then step (answer before the step)"),
        Signal(f"{ctl}_counter", 8, 8, minimum=0, maximum=255, comment="exchange number mod 256"),
        Signal(f"{ctl}_step", 16, 32, minimum=0, maximum=2 ** 32 - 1, comment="step number k"),
        Signal(f"{ctl}_dt", 48, 16, conversion=BaseConversion.factory(scale=1e-4, offset=0.0), minimum=0,
               maximum=6.5535, unit="s", comment="step size h")], senders=["master"]))
    msgs.append(Message(layout.status_id, st, 8, [
        Signal(f"{st}_status", 0, 8, minimum=0, maximum=1, comment="0 ok, 1 error"),
        Signal(f"{st}_counter", 8, 8, minimum=0, maximum=255, comment="exchange number mod 256"),
        Signal(f"{st}_step", 16, 32, minimum=0, maximum=2 ** 32 - 1, comment="step number k"),
        Signal(f"{st}_crc_in", 48, 8, minimum=0, maximum=255,
               comment="CRC-8/SAE-J1850 of the data of the input frames and CONTROL the node acted on"),
        Signal(f"{st}_crc_out", 56, 8, minimum=0, maximum=255,
               comment="CRC-8/SAE-J1850 of the data of the output frames, flags and this frame's bytes 0-5")],
        senders=[node_name]))
    return Database(messages=msgs, nodes=[Node("master"), Node(node_name)])


def write_dbc(layout: CanLayout, node: str, path, cycle_time_ms: int | None = None) -> Path:
    import cantools

    path = Path(path)
    cantools.database.dump_file(layout_to_dbc(layout, node, cycle_time_ms), str(path))
    return path


def layout_from_dbc(path, variables: dict) -> CanLayout:
    """Read a layout back from a DBC written by :func:`write_dbc` (users may edit ids)."""
    import cantools

    try:
        db = cantools.database.load_file(str(path), strict=True)
    except Exception as exc:  # not a DBC/ARXML/KCD/SYM/CDD, or one cantools cannot parse
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BridgeError(f"{path}: not a usable CAN database (DBC, ARXML, KCD, SYM, CDD): {detail}") from None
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


def dbc_to_arxml(dbc_path, arxml_path) -> Path:
    """The DBC as AUTOSAR 4 ARXML, converted by canmatrix, then completed where canmatrix 1.3
    loses what a reader needs: it writes each linear factor and offset with one decimal
    (``"%.1f"``: this layout's 1e-5 and 1e-6 become 0.0), names a one-scale method
    SCALE_LINEAR (AUTOSAR's LINEAR, which cantools reads), refers to it from the I-SIGNAL only
    (AUTOSAR 4 readers look in the SYSTEM-SIGNAL's PHYSICAL-PROPS) and writes no
    BASE-TYPE-ENCODING (cantools refuses the file). All of it is written back from the DBC; the
    result reads in cantools with every message, signal, bit position and scale of the DBC."""
    import re

    import canmatrix.convert
    import cantools

    dbc_path, arxml_path = Path(dbc_path), Path(arxml_path)
    db = cantools.database.load_file(str(dbc_path), strict=True)
    coeffs = {s.name: (s.offset, s.scale) for m in db.messages for s in m.signals}
    canmatrix.convert.convert(str(dbc_path), str(arxml_path))
    text = arxml_path.read_text()

    def numerator(m):
        name = m.group(1)
        if name not in coeffs:
            return m.group(0)
        offset, scale = coeffs[name]
        block = re.sub(r"<COMPU-NUMERATOR>\s*<V>[^<]*</V>\s*<V>[^<]*</V>",
                       f"<COMPU-NUMERATOR><V>{offset!r}</V><V>{scale!r}</V>", m.group(0), count=1)
        if block.count("<COMPU-SCALE>") == 1:  # one linear scale: AUTOSAR's LINEAR (what cantools reads)
            block = block.replace("<CATEGORY>SCALE_LINEAR</CATEGORY>", "<CATEGORY>LINEAR</CATEGORY>", 1)
        return block

    text = re.sub(r"<COMPU-METHOD>\s*<SHORT-NAME>([^<]+)</SHORT-NAME>.*?</COMPU-METHOD>", numerator, text,
                  flags=re.S)

    def encoding(m):
        enc = "2C" if m.group(1).startswith("sint") else "NONE"
        return m.group(0).replace("</BASE-TYPE-SIZE>", f"</BASE-TYPE-SIZE><BASE-TYPE-ENCODING>{enc}"
                                                        "</BASE-TYPE-ENCODING>", 1)

    text = re.sub(r"<SW-BASE-TYPE>\s*<SHORT-NAME>(\w+)</SHORT-NAME>.*?</SW-BASE-TYPE>", encoding, text, flags=re.S)
    methods = set(re.findall(r"<COMPU-METHOD>\s*<SHORT-NAME>([^<]+)</SHORT-NAME>", text))

    def physical(m):  # AUTOSAR 4 readers find a signal's scaling through its system signal
        name = m.group(1)
        if name not in methods or "<PHYSICAL-PROPS>" in m.group(0):
            return m.group(0)
        props = (f"<PHYSICAL-PROPS><SW-DATA-DEF-PROPS-VARIANTS><SW-DATA-DEF-PROPS-CONDITIONAL>"
                 f'<COMPU-METHOD-REF DEST="COMPU-METHOD">/DataType/Semantics/{name}</COMPU-METHOD-REF>'
                 f"</SW-DATA-DEF-PROPS-CONDITIONAL></SW-DATA-DEF-PROPS-VARIANTS></PHYSICAL-PROPS>")
        return m.group(0).replace("</SYSTEM-SIGNAL>", props + "</SYSTEM-SIGNAL>")

    text = re.sub(r"<SYSTEM-SIGNAL>\s*<SHORT-NAME>([^<]+)</SHORT-NAME>.*?</SYSTEM-SIGNAL>", physical, text, flags=re.S)
    arxml_path.write_text(text)
    return arxml_path
