"""Results on disk that survive: rows written while the run goes, every file replaced whole.

A scenario's outputs are written into a staging folder next to the target
(``.<name>.partial-<pid>``): ``results.csv`` grows there row block by row block during the run;
metadata, summary and figures follow; then the staging folder replaces the target folder.
A crash or a kill leaves the earlier results untouched and what was computed in the staging
folder; a full disk stops the run with one :class:`~cosim_core.errors.ResultsError`, removes
the staging folder and leaves the earlier results as they were.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from pathlib import Path

from .errors import ResultsError


def _oserror(what, path, exc: OSError) -> ResultsError:
    err = ResultsError(f"{path}: {what} failed ({exc.strerror or exc}); earlier results were left as they were")
    err.strerror = exc.strerror
    return err


class ResultsWriter:
    """``results.csv`` (header ``time,<component>.<variable>...``; numbers ``%.17g``: exact, a
    run and its replay compare bit for bit from disk; Booleans 1/0; String values quoted),
    written as rows arrive."""

    def __init__(self, path, columns, types=None):
        self.path = Path(path)
        self.columns = list(columns)
        self.text = [j for j, ty in enumerate(types or ()) if ty == "String"]
        self._fmt = ",".join("%s" if j in self.text else "%.17g" for j in range(len(self.columns))) + "\n"
        try:
            self._f = open(self.path, "w")
            self._f.write(",".join(self.columns) + "\n")
        except OSError as exc:
            raise _oserror("writing", self.path, exc) from None

    def write(self, rows) -> None:
        fmt = self._fmt
        if self.text:  # text quoted as CSV does ("" for a quote)
            rows = [[_quote(x) if j in self.text else x for j, x in enumerate(r)] for r in rows]
        self._f.write("".join(fmt % tuple(r) for r in rows))
        self._f.flush()

    def close(self) -> None:
        f, self._f = self._f, None
        if f is not None:
            try:
                f.close()
            except OSError as exc:
                raise _oserror("writing", self.path, exc) from None


def _quote(text) -> str:
    return '"' + str(text).replace('"', '""') + '"'


def strict(value):
    """JSON without NaN/Infinity (not JSON): non-finite floats become null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict(v) for v in value]
    return value


def write_json(path, data) -> None:
    """``data`` as strict JSON (non-finite numbers as null), replacing ``path`` whole."""
    text = json.dumps(strict(data), indent=2, default=str, allow_nan=False) + "\n"
    write_text(path, text)


def write_text(path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise _oserror("writing", path, exc) from None


def staging_dir(target) -> Path:
    """A fresh staging folder next to ``target``."""
    target = Path(target)
    stage = target.parent / f".{target.name}.partial-{os.getpid()}"
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(stage, ignore_errors=True)
        stage.mkdir()
    except OSError as exc:
        raise _oserror("creating the output folder", target.parent, exc) from None
    return stage


def publish(stage, target) -> None:
    """Replace ``target`` by ``stage``: the old folder is moved aside first, then removed."""
    stage, target = Path(stage), Path(target)
    old = target.parent / f".{target.name}.old-{os.getpid()}"
    try:
        if target.exists():
            shutil.rmtree(old, ignore_errors=True)
            os.rename(target, old)
        os.rename(stage, target)
    except OSError as exc:
        if old.exists() and not target.exists():
            os.rename(old, target)
        raise _oserror("publishing", target, exc) from None
    shutil.rmtree(old, ignore_errors=True)


def discard(stage) -> None:
    shutil.rmtree(stage, ignore_errors=True)


class FiguresNotWritten(ResultsError):
    """The figures could not be written: the results and the summary (status "error") are
    published without them."""


def figures_not_written(exc: OSError, stage, *records) -> FiguresNotWritten:
    """After a figure write failed (a full disk): remove the cut figures and record the failure
    in ``records`` (``(metadata, summary)``, rewritten); one that cannot be rewritten is removed
    (a folder never says "ok" about itself wrongly)."""
    stage = Path(stage)
    shutil.rmtree(stage / "figures", ignore_errors=True)
    why = f"results kept, figures could not be written: {getattr(exc, 'strerror', None) or exc}"
    for record, name in zip(records, ("metadata.json", "summary.json")):
        record.update(status="error", error=why)
        try:
            write_json(stage / name, record)
        except OSError:
            (stage / name).unlink(missing_ok=True)
    return FiguresNotWritten(why)
