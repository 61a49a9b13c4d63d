"""The two changes this project makes to pythonfmu's native library, checked at build time.

**1. The exit-time fix.**

pythonfmu 0.7.0's Linux library (``binaries/linux64/<model>.so``, a copy of
``libpythonfmu-export.so``) keeps the interpreter guard in a static
``std::shared_ptr<PyState> pyState`` and also resets it from an ELF destructor
(``__attribute__((destructor)) onLibraryUnload`` -> ``finalizePythonInterpreter``, which does
``pyState = nullptr``; ``src/pythonfmu/PySlaveInstance.cpp``). At process exit glibc first runs
the C++ exit handlers, which destroy ``pyState`` (and with it the PyState, finalizing an
interpreter the library started), and only then the ELF destructors: the assignment then
releases the control block a second time (use after free; seen as "free(): corrupted unsorted
chunks" in C hosts that called the FMU state functions, and as aborts at exit of Python hosts).

The static destructor already does everything ``finalizePythonInterpreter`` would, so the fix
is to make that function return at once: its first instruction (``endbr64``, ``f3 0f 1e fa``)
gets ``ret`` (``c3``) as its first byte. The build refuses any library other than the one this
was established on (SHA-256 below), finds the function through the ELF dynamic symbol table
(no fixed offset), checks the bytes it replaces and the result. The Windows DLL is left alone:
there ``DllMain(DLL_PROCESS_DETACH)`` runs before the C runtime destroys the static, so the
order is the safe one.

**2. The recorded libpython dependency.** pythonfmu's library calls the Python C API but is
not linked to libpython: in a Python host the symbols come from the running interpreter, in a
C/C++ host ``dlopen`` fails (``undefined symbol: _Py_NoneStruct``) unless libpython was loaded
by hand (``LD_PRELOAD``). The build adds the building interpreter's libpython soname
(``INSTSONAME``, e.g. ``libpython3.11.so.1.0``) as a ``DT_NEEDED`` entry and that
interpreter's library folder as ``DT_RUNPATH`` (patchelf), so any host finds it there or on
the loader's usual path. A dependency of a library that the host opened with ``RTLD_LOCAL``
(the usual way) is not in the global scope, though, and Python's own extension modules
(``math``, numpy's) are not linked to libpython: they find its symbols only in the global
scope. So the FMU also ships ``binaries/linux64/libformation_pyglobal.so`` (compiled here from
:data:`HELPER_C`, needed by the FMU's library, found through ``$ORIGIN``): its constructor
re-opens the already loaded libpython with ``RTLD_GLOBAL | RTLD_NOLOAD``, which makes its
symbols global before pythonfmu starts the interpreter. In a host that already has the
interpreter loaded (fmpy on a shared-libpython Python) the soname is the one already mapped:
nothing more is loaded. The build refuses a Python without a shared libpython
(``Py_ENABLE_SHARED`` 0: there is no library to record) or without a C compiler (``cc``, for
the helper) unless ``FORMATION_NO_LIBPYTHON=1`` is set (then C hosts need ``LD_PRELOAD`` of
libpython, as for pythonfmu's own FMUs).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import struct
import subprocess
import sys
import sysconfig
import tempfile

from orchestrator.core.errors import FormationError

# SHA-256 of pythonfmu 0.7.0's resources/binaries/linux64/libpythonfmu-export.so (PyPI wheel)
PYTHONFMU_LINUX64_SHA256 = "4be156a552c16f30eb4395805c59855d8d4086056d0f165442565f6c5fbac0c9"
SYMBOL = b"finalizePythonInterpreter"
PROLOGUE = bytes.fromhex("f30f1efa")  # endbr64
RET = 0xC3


class NativePatchError(FormationError, RuntimeError):
    """pythonfmu's native library is not the one whose defect this build corrects."""


def _symbol_offset(data: bytes, name: bytes) -> tuple[int, int]:
    """(file offset, size) of the function ``name`` in an ELF64 little-endian shared object."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise NativePatchError("not an ELF64 little-endian shared object")
    e_shoff, = struct.unpack_from("<Q", data, 0x28)
    e_shentsize, e_shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize) for i in range(e_shnum)]
    for sh in sections:
        if sh[1] != 11:  # SHT_DYNSYM
            continue
        strtab = sections[sh[6]]
        str_off = strtab[4]
        for off in range(sh[4], sh[4] + sh[5], 24):
            st_name, st_info, _, st_shndx, st_value, st_size = struct.unpack_from("<IBBHQQ", data, off)
            end = data.index(b"\0", str_off + st_name)
            if data[str_off + st_name:end] == name and st_info & 0xF == 2 and st_shndx != 0:  # STT_FUNC, defined
                sec = sections[st_shndx]
                return st_value - sec[3] + sec[4], st_size
    raise NativePatchError(f"no function {name.decode()} in the dynamic symbol table")


def patch_linux_library(data: bytes, where: str = "libpythonfmu-export.so") -> bytes:
    """The library with ``finalizePythonInterpreter`` turned into ``ret`` (see the module doc)."""
    digest = hashlib.sha256(data).hexdigest()
    if digest != PYTHONFMU_LINUX64_SHA256:
        raise NativePatchError(
            f"{where}: SHA-256 {digest} is not pythonfmu 0.7.0's Linux library ({PYTHONFMU_LINUX64_SHA256}); "
            "its exit-time defect was established on that binary only (fmus/native.py): install pythonfmu==0.7.0")
    off, size = _symbol_offset(data, SYMBOL)
    if data[off:off + len(PROLOGUE)] != PROLOGUE or size < len(PROLOGUE):
        raise NativePatchError(f"{where}: {SYMBOL.decode()} starts with {data[off:off + 4].hex()}, "
                               f"expected {PROLOGUE.hex()}")
    out = bytearray(data)
    out[off] = RET
    if not is_patched(bytes(out)):
        raise NativePatchError(f"{where}: patch did not take")
    return bytes(out)


def is_patched(data: bytes) -> bool:
    off, _ = _symbol_offset(data, SYMBOL)
    return data[off] == RET


def _dynamic(data: bytes) -> tuple[list[str], list[str]]:
    """(DT_NEEDED names, DT_RUNPATH/DT_RPATH folders) of an ELF64 little-endian object."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise NativePatchError("not an ELF64 little-endian shared object")
    e_shoff, = struct.unpack_from("<Q", data, 0x28)
    e_shentsize, e_shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = [struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize) for i in range(e_shnum)]
    needed, paths = [], []
    for sh in sections:
        if sh[1] != 6:  # SHT_DYNAMIC
            continue
        str_off = sections[sh[6]][4]
        for off in range(sh[4], sh[4] + sh[5], 16):
            tag, val = struct.unpack_from("<qQ", data, off)
            if tag == 0:
                break
            if tag in (1, 15, 29):  # DT_NEEDED, DT_RPATH, DT_RUNPATH
                s = data[str_off + val:data.index(b"\0", str_off + val)].decode()
                (needed if tag == 1 else paths).extend([s] if tag == 1 else s.split(":"))
    return needed, paths


def libpython() -> tuple[str, str] | None:
    """(soname, folder) of this interpreter's shared libpython; None for a static build."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return None
    soname = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    return soname, sysconfig.get_config_var("LIBDIR")


HELPER = "libformation_pyglobal.so"
HELPER_C = r"""/* Generated by formation-cosim (fmus/native.py): make libpython's symbols global. */
#include <dlfcn.h>
#include <stdio.h>

__attribute__((constructor)) static void formation_pyglobal(void) {
    if (!dlopen(LIBPYTHON, RTLD_NOW | RTLD_GLOBAL | RTLD_NOLOAD))
        fprintf(stderr, "formation FMU: cannot make %s global: %s\n", LIBPYTHON, dlerror());
}
"""


def build_helper(soname: str, folder: str) -> bytes:
    """The helper library of the module doc, compiled for the libpython ``soname``."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise NativePatchError("a C compiler (cc) is needed to build the FMUs' libpython helper "
                               "(Debian: build-essential), or set FORMATION_NO_LIBPYTHON=1")
    with tempfile.TemporaryDirectory(prefix="formation_elf_") as td:
        src, out = os.path.join(td, "pyglobal.c"), os.path.join(td, HELPER)
        with open(src, "w") as f:
            f.write(HELPER_C)
        lib = soname[3:].split(".so")[0]  # libpython3.11.so.1.0 -> python3.11
        p = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", out, src, f'-DLIBPYTHON="{soname}"',
                            "-Wl,--no-as-needed", f"-L{folder}", f"-l{lib}", "-ldl", f"-Wl,-soname,{HELPER}",
                            f"-Wl,-rpath,{folder}", "-Wl,--build-id=none"], capture_output=True, text=True)
        if p.returncode != 0:
            raise NativePatchError(f"compiling {HELPER} failed: {p.stderr.strip()[-1000:]}")
        with open(out, "rb") as f:
            data = f.read()
    needed, _ = _dynamic(data)
    if soname not in needed:
        raise NativePatchError(f"{HELPER} does not depend on {soname} ({needed})")
    return data


def _patchelf() -> str:
    exe = shutil.which("patchelf") or os.path.join(os.path.dirname(sys.executable), "patchelf")
    if not os.path.exists(exe):
        raise NativePatchError("patchelf is needed to record the libpython dependency (pip install patchelf)")
    return exe


def record_libpython(data: bytes, where: str = "libpythonfmu-export.so") -> bytes | None:
    """The library with this interpreter's libpython as a recorded dependency, through the
    helper (module doc, 2); None when FORMATION_NO_LIBPYTHON=1 (nothing to change)."""
    lib = libpython()
    if os.environ.get("FORMATION_NO_LIBPYTHON") == "1":
        return None
    if lib is None:
        raise NativePatchError(f"{where}: this Python ({sys.executable}) has no shared libpython to record; "
                               "C hosts could not load the FMU. Use a Python built with --enable-shared "
                               "or set FORMATION_NO_LIBPYTHON=1 (C hosts then need LD_PRELOAD)")
    soname, folder = lib
    with tempfile.TemporaryDirectory(prefix="formation_elf_") as td:
        path = os.path.join(td, "lib.so")
        with open(path, "wb") as f:
            f.write(data)
        for args in (["--add-needed", soname], ["--add-needed", HELPER], ["--set-rpath", f"$ORIGIN:{folder}"]):
            p = subprocess.run([_patchelf(), *args, path], capture_output=True, text=True)
            if p.returncode != 0:
                raise NativePatchError(f"{where}: patchelf {' '.join(args)} failed: {p.stderr.strip()}")
        with open(path, "rb") as f:
            out = f.read()
    needed, paths = _dynamic(out)
    if soname not in needed or HELPER not in needed or folder not in paths or not is_patched(out):
        raise NativePatchError(f"{where}: libpython not recorded (needed {needed}, runpath {paths})")
    return out


def recorded_libpython(data: bytes) -> tuple[list[str], list[str]]:
    """The libpython entries of a library's dynamic section: (needed, runpath)."""
    needed, paths = _dynamic(data)
    return [n for n in needed if n.startswith("libpython")], paths
