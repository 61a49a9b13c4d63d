"""Modules over 400 lines and functions over 60 lines in the project's packages (not tests).
Exits 1 if there are any.

    python scripts/sizes.py
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("formation_law", "fmus", "orchestrator", "bridges")
MAX_MODULE, MAX_FUNCTION = 400, 60


def main() -> int:
    bad = []
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            text = path.read_text()
            n = len(text.splitlines())
            rel = path.relative_to(ROOT)
            if n > MAX_MODULE:
                bad.append(f"{rel}: {n} lines (module at most {MAX_MODULE})")
            for node in ast.walk(ast.parse(text)):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    length = node.end_lineno - node.lineno + 1
                    if length > MAX_FUNCTION:
                        bad.append(f"{rel}:{node.lineno} {node.name}: {length} lines (function at most {MAX_FUNCTION})")
    print("\n".join(bad) or "sizes ok")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
