"""What a command reports: one line (or a few) for people, or with ``--json`` one JSON object."""

from __future__ import annotations

import json


def emit(args, obj: dict, text: str) -> None:
    """Print ``text``, or with ``--json`` ``obj`` as one JSON object (strict: no NaN)."""
    print(json.dumps(obj, default=str, allow_nan=False) if getattr(args, "json", False) else text, flush=True)
