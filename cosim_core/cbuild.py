"""Small native libraries compiled on the user's machine, once: the compiler and Python's headers
found, the output kept in a per-machine cache under a key of everything that decides its bytes,
written atomically (a concurrent build reads the old file, none or the whole new one)."""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sysconfig
import tempfile
from pathlib import Path

CACHE_ENV = "FORMATION_FMU_CACHE"  # the built FMUs' folder; compiled libraries live beside it


class CompileError(RuntimeError):
    """A library could not be compiled here (no compiler, no headers, the compiler failed)."""


def compiler(cpp: bool) -> str | None:
    names = ("c++", "g++", "clang++") if cpp else ("cc", "gcc", "clang")
    return next((p for p in map(shutil.which, names) if p), None)


def python_headers() -> str | None:
    inc = sysconfig.get_paths().get("include")
    return inc if inc and os.path.isfile(os.path.join(inc, "Python.h")) else None


def cache_dir(name: str) -> Path:
    """``$FORMATION_FMU_CACHE/../<name>``, by default ``~/.cache/formation-cosim/<name>``."""
    fmu_cache = os.environ.get(CACHE_ENV)
    base = Path(fmu_cache).parent if fmu_cache else Path.home() / ".cache" / "formation-cosim"
    return base / name


def key(cc: str, inc: str, files: dict, flags: list) -> str:
    """What decides the compiled bytes: the sources, the flags, the compiler, the headers."""
    h = hashlib.sha256()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    for part in [*(f"{k}\0{v}" for k, v in sorted(files.items())), " ".join(flags), cc, version,
                 Path(inc, "patchlevel.h").read_text(errors="replace")]:
        h.update(part.encode("latin-1", errors="replace") + b"\0")
    return h.hexdigest()[:16]


def store(path: Path, data: bytes) -> bool:
    """Write ``data`` to ``path`` atomically; False (and no part file left) where it cannot be
    written (a read-only or full cache: the caller compiles again next time)."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".lib.", dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
        return True
    except OSError:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        return False


def compile_files(cc: str, files: dict, flags: list, out: str, what: str) -> bytes:
    """``files`` (relative path -> text, latin-1) written to a temporary folder and compiled
    there with ``cc flags`` (relative names only: no folder of this machine in the output);
    the bytes of ``out``."""
    with tempfile.TemporaryDirectory(prefix="formation_cc_") as td:
        for rel, text in files.items():
            p = Path(td) / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(text.encode("latin-1"))
        p = subprocess.run([cc, *flags], capture_output=True, text=True, cwd=td)
        if p.returncode != 0:
            raise CompileError(f"compiling {what} failed: {p.stderr.strip()[-1500:]}")
        return (Path(td) / out).read_bytes()
