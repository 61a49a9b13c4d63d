"""``--format mcap``: a run as one MCAP file (``results.mcap``), for Foxglove and every MCAP
reader. The channels are those of :mod:`.topics` (JSON messages, each channel with its JSON
schema); the CAN frames of each ``[remote.*] record`` log go on ``/can/<component>``; the
scenario, the run's status and the summary are MCAP metadata records."""

from __future__ import annotations

import json
from pathlib import Path

from cosim_core.errors import ScenarioError
from cosim_core.results import strict
from orchestrator.run.topics import TOPIC_ALARMS, AlarmEdges, Layout, encode, log_time

CAN_SCHEMA = {"title": "formation_cosim.CanFrame", "type": "object", "properties": {
    "timestamp": {"type": "number", "description": "bus time [s] from the first frame of the record"},
    "arbitration_id": {"type": "integer"}, "is_extended_id": {"type": "boolean"},
    "is_remote_frame": {"type": "boolean"}, "is_rx": {"type": "boolean", "description": "received by the master"},
    "dlc": {"type": "integer"}, "data": {"type": "string", "description": "payload, hex"}}}
NEEDS = "results as MCAP need the mcap package: pip install 'formation-cosim[foxglove]'"


def check_available(name: str) -> None:
    import importlib.util

    if importlib.util.find_spec("mcap") is None:
        raise ScenarioError(f"{name}: {NEEDS}")


def write_mcap(res, system, sc, meta, summary, path) -> Path:
    """Write ``res`` (a :class:`~cosim_core.master.Result`) of scenario ``sc`` to ``path``."""
    from mcap.writer import Writer

    layout = Layout(res.columns, res.units, res.types, list(system.components))
    path = Path(path)
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="formation-cosim")
        ids = {}
        for topic, schema in layout.all_schemas().items():
            sid = w.register_schema(name=schema["title"], encoding="jsonschema", data=json.dumps(schema).encode())
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        edges = AlarmEdges(layout)
        for seq, row in enumerate(res.data):
            t = log_time(float(row[0]))
            for topic, msg in layout.messages(row):
                w.add_message(ids[topic], log_time=t, publish_time=t, data=encode(msg), sequence=seq)
            for at, ev in edges.feed(row):
                ta = log_time(at)
                w.add_message(ids[TOPIC_ALARMS], log_time=ta, publish_time=ta, data=encode(ev), sequence=seq)
        for comp, spec in sorted((n, c.remote or {}) for n, c in system.components.items()):
            if spec.get("record"):  # as the run placed it (orchestrator.run.paths)
                _can_frames(w, comp, spec["record"], float(res.time[0]) if len(res.time) else 0.0)
        w.add_metadata("formation-cosim", {
            "scenario": sc.name, "title": sc.title or "", "status": str(meta.get("status")),
            "error": str(meta.get("error") or ""), "step": repr(meta.get("step")), "units": json.dumps(meta["units"])})
        w.add_metadata("summary", {"json": json.dumps(strict(summary), default=str, allow_nan=False)})
        w.finish()
    return path


def _can_frames(w, comp: str, record, t0: float) -> None:
    """The frames of a python-can log on ``/can/<component>``, at bus time from the first frame
    (the run's first exchange, at its start time t0)."""
    import can

    sid = w.register_schema(name=CAN_SCHEMA["title"], encoding="jsonschema", data=json.dumps(CAN_SCHEMA).encode())
    ch = w.register_channel(topic="/can/" + comp.replace(".", "/"), message_encoding="json", schema_id=sid)
    first = None
    for seq, m in enumerate(can.LogReader(str(record))):
        first = m.timestamp if first is None else first
        rel = m.timestamp - first
        t = log_time(t0 + rel)
        w.add_message(ch, log_time=t, publish_time=t, sequence=seq, data=encode({
            "timestamp": rel, "arbitration_id": m.arbitration_id, "is_extended_id": bool(m.is_extended_id),
            "is_remote_frame": bool(m.is_remote_frame), "is_rx": bool(m.is_rx), "dlc": m.dlc,
            "data": bytes(m.data).hex()}))
