"""Bounded extraction of the archives a user hands us (.fmu, .ssp): entry names that stay in
the target folder, and a ceiling on the total size, checked before anything is written."""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import zipfile
from pathlib import Path, PurePosixPath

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


_EXTRACTED: dict[str, str] = {}


def extracted_once(path: str) -> str:
    """Extract an FMU once per process (shared by all its instances)."""
    key = str(Path(path).resolve())
    if key not in _EXTRACTED:
        d = tempfile.mkdtemp(prefix="formation_fmu_")
        try:
            extract(key, d, what="FMU")
        except BaseException:
            shutil.rmtree(d, ignore_errors=True)
            raise
        _EXTRACTED[key] = d
    return _EXTRACTED[key]


@atexit.register
def _cleanup():
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)
