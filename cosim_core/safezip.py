"""Bounded extraction of the archives a user hands us (.fmu, .ssp): entry names that stay in
the target folder, and a ceiling on the total size, checked before anything is written."""

from __future__ import annotations

import os
import re
import shutil
import tempfile
import time
import zipfile
from pathlib import Path, PurePosixPath

from .context import CONTEXT
from .errors import SystemDescriptionError

# ceiling on what one archive may expand to (FORMATION_MAX_EXTRACT_MB moves it)
MAX_EXTRACT_BYTES = int(float(os.environ.get("FORMATION_MAX_EXTRACT_MB", "1024")) * 2**20)
MAX_ENTRIES = 100_000
MAX_MODEL_DESCRIPTION = 64 * 2**20
_ORIGINS: dict = {}  # extraction folder -> what the user named (for messages)


def display(path) -> str:
    """``path`` as the user knows it: inside an extracted archive, ``archive!entry``."""
    p = str(path)
    for folder, label in _ORIGINS.items():
        if p.startswith(folder + os.sep):
            return f"{label}!{p[len(folder) + 1:]}"
    return p


def check_fmu_archive(path) -> None:
    """An FMU whose modelDescription.xml can be read without expanding a bomb."""
    try:
        with zipfile.ZipFile(path) as z:
            info = z.getinfo("modelDescription.xml")
    except KeyError:
        raise SystemDescriptionError(f"{display(path)}: not an FMU (no modelDescription.xml)") from None
    except (zipfile.BadZipFile, OSError) as exc:
        raise SystemDescriptionError(f"{display(path)}: not an FMU ({exc})") from None
    if info.file_size > MAX_MODEL_DESCRIPTION:
        raise SystemDescriptionError(f"{display(path)}: modelDescription.xml of {info.file_size / 2**20:.0f} MiB "
                                     f"(at most {MAX_MODEL_DESCRIPTION / 2**20:.0f} MiB)")


def extract(path, dest, what: str = "archive", limit: int | None = None) -> Path:
    """Extract the zip ``path`` into ``dest``; SystemDescriptionError (naming ``path``) if it is
    not a zip, names a file outside ``dest``, or expands beyond ``limit`` bytes."""
    limit = MAX_EXTRACT_BYTES if limit is None else limit
    dest = Path(dest)
    _ORIGINS[str(dest)] = str(path)
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
            if len(infos) > MAX_ENTRIES:
                raise SystemDescriptionError(f"{path}: {what} has {len(infos)} entries (at most {MAX_ENTRIES})")
            total = sum(i.file_size for i in infos)
            if total > limit:
                raise SystemDescriptionError(f"{path}: {what} expands to {total / 2**20:.0f} MiB, more than the "
                                             f"{limit / 2**20:.0f} MiB allowed (FORMATION_MAX_EXTRACT_MB)")
            for info in infos:
                name = PurePosixPath(info.filename.replace("\\", "/"))
                if name.is_absolute() or ".." in name.parts:
                    raise SystemDescriptionError(f"{path}: {what} entry {info.filename!r} points outside the archive")
                target = dest.joinpath(*name.parts)
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with z.open(info) as src, open(target, "wb") as out:
                    shutil.copyfileobj(src, out, 1 << 20)
                if info.external_attr >> 16 & 0o111:
                    target.chmod(0o755)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, NotImplementedError, EOFError) as exc:
        raise SystemDescriptionError(f"{path}: not a readable {what} ({exc})") from None
    return dest


def extracted_once(path: str) -> str:
    """Extract an FMU once per process (shared by all its instances)."""
    key = str(Path(path).resolve())
    extracted = CONTEXT.extracted
    # a folder removed under this process (by hand, by a sweep that judged it stale) is
    # extracted again: pythonfmu reads its entry module from it at every instantiation
    if key not in extracted or not os.path.isdir(extracted[key]):
        d = owned_tempdir("fmu")
        try:
            extract(key, d, what="FMU")
        except BaseException:
            shutil.rmtree(d, ignore_errors=True)
            raise
        extracted[key] = d  # removed at exit (context.py)
    return extracted[key]


# --- temporary folders that outlive a killed process -----------------------------------------

_OWNED = re.compile(r"formation_(fmu|ssp)_(\d+)-(\d*)_\w+")
_LEGACY = re.compile(r"formation_(fmu|ssp)_\w+")  # before the owner was in the name


def _start_time(pid: int) -> str:
    """The process's start time in clock ticks since boot (``/proc/<pid>/stat``), "" where
    there is no /proc: with the pid, it tells a live owner from a reused pid."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        return stat[stat.rindex(")") + 2:].split()[19]
    except (OSError, ValueError, IndexError):
        return ""


def _alive(pid: int, start: str) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # another user's live process
    return not start or _start_time(pid) in ("", start)


def owned_tempdir(kind: str) -> str:
    """A temporary folder named after this process (``formation_<kind>_<pid>-<start>_XXXX``),
    removed at exit; the first one of each process also removes those whose process is gone
    (killed with SIGKILL: no exit handler ran)."""
    if not CONTEXT.swept:
        CONTEXT.swept = True
        sweep_stale()
    return tempfile.mkdtemp(prefix=f"formation_{kind}_{os.getpid()}-{_start_time(os.getpid())}_")


def sweep_stale(folder=None, legacy_age_s: float = 86400.0) -> list:
    """Remove the extraction folders in ``folder`` (the temporary folder) whose process is gone,
    and those of the older naming untouched for ``legacy_age_s``; returns the removed ones."""
    removed = []
    for d in Path(folder or tempfile.gettempdir()).glob("formation_*_*"):
        m = _OWNED.fullmatch(d.name)
        try:
            if m:
                if _alive(int(m[2]), m[3]):
                    continue
            elif not _LEGACY.fullmatch(d.name) or time.time() - d.stat().st_mtime < legacy_age_s:
                continue
        except OSError:
            continue
        shutil.rmtree(d, ignore_errors=True)
        removed.append(d)
    return removed
