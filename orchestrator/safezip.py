"""Bounded extraction of the archives a user hands us (.fmu, .ssp): entry names that stay in
the target folder, and a ceiling on the total size, checked before anything is written."""

from __future__ import annotations

import os
import shutil
import zipfile
from pathlib import Path, PurePosixPath

from .errors import SystemDescriptionError

# ceiling on what one archive may expand to (FORMATION_MAX_EXTRACT_MB moves it)
MAX_EXTRACT_BYTES = int(float(os.environ.get("FORMATION_MAX_EXTRACT_MB", "1024")) * 2**20)
MAX_ENTRIES = 100_000


def extract(path, dest, what: str = "archive", limit: int | None = None) -> Path:
    """Extract the zip ``path`` into ``dest``; SystemDescriptionError (naming ``path``) if it is
    not a zip, names a file outside ``dest``, or expands beyond ``limit`` bytes."""
    limit = MAX_EXTRACT_BYTES if limit is None else limit
    dest = Path(dest)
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
