"""How a run looks to robotics tools (Foxglove, MCAP readers): one channel per component, the
formation's poses, the alarms as log events. Written once, used by the MCAP file
(:mod:`.mcap_log`) and the live server (:mod:`.live`).

- ``/<component>`` (``leader.plant`` is ``/leader/plant``): one message per recorded row, every
  recorded signal of the component a field (``pose.x`` is ``pose_x``, ``residual[2]`` is
  ``residual_2``), its JSON schema giving each field's type, unit and the signal's name;
- ``/formation/poses``: ``foxglove.PosesInFrame`` of the robots (and the cart) in frame ``world``,
  for the 3D panel;
- ``/alarms``: ``foxglove.Log``, one message per alarm as it is raised (a Boolean output named
  ``alarm`` going true), at the time it was raised.

Message times are the simulated time (ns from t = 0)."""

from __future__ import annotations

import json
import math
import re

TOPIC_POSES, TOPIC_ALARMS = "/formation/poses", "/alarms"
JSON_TYPES = {"Real": "number", "Integer": "integer", "Enumeration": "integer", "Boolean": "boolean",
              "String": "string"}
POSES_SCHEMA = {"title": "foxglove.PosesInFrame", "type": "object", "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    "frame_id": {"type": "string"},
    "poses": {"type": "array", "items": {"type": "object", "properties": {
        "position": {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}},
        "orientation": {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}}}}}}
LOG_SCHEMA = {"title": "foxglove.Log", "type": "object", "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
    "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"},
    "line": {"type": "integer"}}}


def field_name(variable: str) -> str:
    """``pose.x`` -> ``pose_x``, ``residual[2]`` -> ``residual_2``: a key Foxglove's message
    paths address as it is."""
    return re.sub(r"\W", "_", re.sub(r"\[(\d+)\]", r"_\1", variable)).strip("_")


def stamp(t: float) -> dict:
    ns = int(round(t * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def log_time(t: float) -> int:
    return max(0, int(round(t * 1e9)))


class Layout:
    """The channels of a run with ``columns`` (``time`` first), their ``units`` and FMI
    ``types``, for a system with the components ``components``."""

    def __init__(self, columns, units, types, components):
        names = sorted(components, key=len, reverse=True)  # 'f1.ctrl' before 'f1'
        self.channels: dict[str, list] = {}  # topic -> [(column index, field, variable)]
        self.schemas: dict[str, dict] = {}
        units = list(units) if units else [""] * len(columns)
        types = list(types) if types else ["Real"] * len(columns)
        for j, col in enumerate(columns):
            if j == 0:
                continue
            comp = next((c for c in names if col.startswith(c + ".")), col.rsplit(".", 1)[0])
            var = col[len(comp) + 1:]
            topic = "/" + comp.replace(".", "/")
            fields = self.channels.setdefault(topic, [])
            key = field_name(var)
            if any(f == key for _, f, _ in fields):  # two names one key: keep the signal's own name
                key = var
            fields.append((j, key, var))
            schema = self.schemas.setdefault(topic, {"title": comp, "type": "object", "properties": {}})
            unit = units[j] or ""
            ty = JSON_TYPES.get(types[j], "number")  # a non-finite Real is null (JSON has no NaN)
            schema["properties"][key] = {"type": [ty, "null"] if ty == "number" else ty,
                                         "description": f"{col}" + (f" [{unit}]" if unit else "")}
        self.types = types
        self.poses = _pose_columns(columns)
        at = {c: j for j, c in enumerate(columns)}
        self.alarms = [(j, c, at.get(c + "_time")) for j, c in enumerate(columns) if c.endswith(".alarm") and
                       types[j] in ("Boolean", "Real", "Integer")]

    def messages(self, row) -> list[tuple[str, dict]]:
        """(topic, message) of every channel at one recorded row."""
        out = [(topic, {key: _value(row[j], self.types[j]) for j, key, _ in fields})
               for topic, fields in self.channels.items()]
        if self.poses:
            out.append((TOPIC_POSES, {"timestamp": stamp(float(row[0])), "frame_id": "world", "poses": [
                _pose(row[jx], row[jy], row[jt]) for _, jx, jy, jt in self.poses]}))
        return out

    def all_schemas(self) -> dict[str, dict]:
        s = dict(self.schemas)
        if self.poses:
            s[TOPIC_POSES] = POSES_SCHEMA
        s[TOPIC_ALARMS] = LOG_SCHEMA
        return s


class AlarmEdges:
    """The alarms raised as rows come: each ``.alarm`` column going from false to true is one
    ``foxglove.Log`` message (level 3), named after its component, at the instant the component
    reports in ``alarm_time`` (the recording instant where it has none)."""

    def __init__(self, layout: Layout):
        self.cols = layout.alarms
        self.state = {j: False for j, _, _ in self.cols}

    def feed(self, row) -> list[tuple[float, dict]]:
        """(time, message) of every alarm raised by ``row``."""
        events = []
        for j, col, jt in self.cols:
            on = bool(row[j]) and not (isinstance(row[j], float) and math.isnan(row[j]))
            if on and not self.state[j]:
                t = float(row[0])
                if jt is not None and 0.0 <= float(row[jt]) <= t:  # -1: not set
                    t = float(row[jt])
                comp = col[: -len(".alarm")]
                events.append((t, {"timestamp": stamp(t), "level": 3, "name": comp, "file": "", "line": 0,
                                   "message": f"{comp}: alarm at {t:.6g} s"}))
            self.state[j] = on
        return events


def _pose_columns(columns) -> list:
    """(name, x, y, theta column) of every component with pose.x/y/theta (robots, the cart)."""
    idx = {c: j for j, c in enumerate(columns)}
    out = []
    for c, j in idx.items():
        if c.endswith(".pose.x"):
            base = c[: -len(".x")]
            if base + ".y" in idx and base + ".theta" in idx:
                out.append((base, j, idx[base + ".y"], idx[base + ".theta"]))
    return out


def _pose(x, y, theta) -> dict:
    """A pose in the plane; a diverged robot's (a non-finite value) at the origin, unrotated."""
    x, y, theta = float(x), float(y), float(theta)
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        x = y = theta = 0.0
    h = 0.5 * theta
    return {"position": {"x": x, "y": y, "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(h), "w": math.cos(h)}}


def _value(v, ty):
    if ty == "Boolean":
        return bool(v)
    if ty in ("Integer", "Enumeration"):
        return int(v)
    if ty == "String":
        return str(v)
    v = float(v)
    return v if math.isfinite(v) else None  # JSON has no NaN: null, as in summary.json


def encode(message: dict) -> bytes:
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
