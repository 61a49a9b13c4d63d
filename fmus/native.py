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

**2. libpython found at load time.** pythonfmu's library calls the Python C API but is not
linked to libpython: in a Python host the symbols come from the running interpreter, in a
C/C++ host ``dlopen`` fails (``undefined symbol: _Py_NoneStruct``). No library of an FMU may
record where libpython was on the building machine (a colleague's host would map a second
runtime, or none). So the FMU's ``binaries/linux64/<Model>.so`` is a small loader compiled here
from ``fmus/loader.c``, linked to nothing but libc: at the first ``fmi2Instantiate`` it finds a
libpython (the one in the process, ``FORMATION_LIBPYTHON``, the building Python's soname on
the loader's path, ``FORMATION_PYTHON_ENV``), makes its symbols global (Python's extension
modules, numpy's too, are not linked to libpython and find its symbols only in the global
scope), opens pythonfmu's library, shipped beside it as ``<Model>_pythonfmu.so``, and forwards
every fmi2 call. The build checks that neither library records a libpython or any folder, and
that the loader exports exactly pythonfmu's fmi2 functions. It needs a C compiler (``cc``) and
fmpy's copy of the FMI 2.0 headers; ``FORMATION_NO_LIBPYTHON=1`` ships pythonfmu's library
alone instead (C hosts then need ``LD_PRELOAD`` of libpython, as for pythonfmu's own FMUs).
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

from cosim_core.errors import FormationError
from fmus import names

# SHA-256 of pythonfmu 0.7.0's resources/binaries/linux64/libpythonfmu-export.so (PyPI wheel)
PYTHONFMU_LINUX64_SHA256 = "4be156a552c16f30eb4395805c59855d8d4086056d0f165442565f6c5fbac0c9"
SYMBOL = b"finalizePythonInterpreter"
PROLOGUE = bytes.fromhex("f30f1efa")  # endbr64
RET = 0xC3


class NativePatchError(FormationError, RuntimeError):
    """pythonfmu's native library is not the one whose defect this build corrects."""


def _sections(data: bytes) -> list:
    """The section headers of an ELF64 little-endian object."""
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise NativePatchError("not an ELF64 little-endian shared object")
    e_shoff, = struct.unpack_from("<Q", data, 0x28)
    e_shentsize, e_shnum = struct.unpack_from("<HH", data, 0x3A)
    return [struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize) for i in range(e_shnum)]


def _functions(data: bytes):
    """(name, file offset, size) of each defined function of the dynamic symbol table."""
    sections = _sections(data)
    for sh in sections:
        if sh[1] != 11:  # SHT_DYNSYM
            continue
        str_off = sections[sh[6]][4]
        for off in range(sh[4], sh[4] + sh[5], 24):
            st_name, st_info, _, st_shndx, st_value, st_size = struct.unpack_from("<IBBHQQ", data, off)
            if st_info & 0xF == 2 and st_shndx != 0:  # STT_FUNC, defined
                sec = sections[st_shndx]
                yield (data[str_off + st_name:data.index(b"\0", str_off + st_name)], st_value - sec[3] + sec[4],
                       st_size)


def _symbol_offset(data: bytes, name: bytes) -> tuple[int, int]:
    """(file offset, size) of the function ``name`` in an ELF64 little-endian shared object."""
    for fn, off, size in _functions(data):
        if fn == name:
            return off, size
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
    sections = _sections(data)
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


LOADER_C = os.path.join(os.path.dirname(os.path.abspath(__file__)), "loader.c")
LOADER3_C = os.path.join(os.path.dirname(os.path.abspath(__file__)), "loader3.c")  # FMI 3.0
LOADER_H = os.path.join(os.path.dirname(os.path.abspath(__file__)), "loader_common.h")


def libpython_soname() -> str:
    """The building Python's libpython soname (``libpython3.11.so.1.0``), also for a Python
    built without a shared library (its soname is the one a shared build of it has)."""
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    if sysconfig.get_config_var("Py_ENABLE_SHARED") and soname.startswith("libpython") and ".so" in soname:
        return soname
    return f"libpython{sys.version_info[0]}.{sys.version_info[1]}{sys.abiflags}.so.1.0"


def real_name(model: str) -> str:
    """The file name of pythonfmu's library in an FMU whose binary is the loader."""
    return names.pythonfmu_library(model)


def _exports(data: bytes, prefix: str = "fmi2") -> set[str]:
    """The defined fmi2 (or fmi3) functions of an ELF64 shared object's dynamic symbol table."""
    return {fn.decode() for fn, _, _ in _functions(data) if fn.startswith(prefix.encode())}


def build_loader(model: str, pythonfmu_library: bytes, fmi: int = 2) -> bytes:
    """The loader of the module doc (2) for ``model``, checked against pythonfmu's library
    (FMI 3.0: ``loader3.c``, against pythonfmu3's)."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise NativePatchError("a C compiler (cc) is needed to build the FMUs' loader (Debian: build-essential), "
                               "or set FORMATION_NO_LIBPYTHON=1")
    headers = os.path.join(os.path.dirname(fmpy.__file__), "c-code")
    with tempfile.TemporaryDirectory(prefix="formation_elf_") as td:
        # compiled by a relative name: no folder in the output
        shutil.copy(LOADER3_C if fmi == 3 else LOADER_C, os.path.join(td, "loader.c"))
        shutil.copy(LOADER_H, os.path.join(td, "loader_common.h"))
        out = f"{model}.so"
        stdlib = f"python{sys.version_info[0]}.{sys.version_info[1]}"
        p = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-fvisibility=hidden", "-Wall", "-fno-ident", "-s",
                            "-I", headers, f'-DMODEL="{model}"', f'-DLIBPYTHON="{libpython_soname()}"',
                            f'-DREAL="{real_name(model)}"', f'-DSTDLIB="{stdlib}"', "-o", out,
                            "loader.c", "-ldl", "-lpthread",
                            f"-Wl,-soname,{out}", "-Wl,--build-id=none"], capture_output=True, text=True, cwd=td)
        if p.returncode != 0:
            raise NativePatchError(f"compiling the FMU loader (fmus/loader.c) failed: {p.stderr.strip()[-1000:]}")
        with open(os.path.join(td, out), "rb") as f:
            data = f.read()
    check_portable(data, f"{model}.so")
    prefix = f"fmi{fmi}"
    if _exports(data, prefix) != _exports(pythonfmu_library, prefix):
        diff = sorted(_exports(data, prefix) ^ _exports(pythonfmu_library, prefix))
        raise NativePatchError(f"{model}.so: the loader exports {diff} differently from pythonfmu's library")
    return data


def check_portable(data: bytes, where: str) -> None:
    """A library that records no libpython and no folder (the module doc, 2)."""
    needed, paths = _dynamic(data)
    bad = [n for n in needed if n.startswith("libpython") or "/" in n] + paths
    if bad:
        raise NativePatchError(f"{where}: records {bad}: an FMU's library names no libpython and no folder")


def recorded_paths(data: bytes) -> tuple[list[str], list[str]]:
    """(DT_NEEDED, DT_RUNPATH/DT_RPATH) of a library."""
    return _dynamic(data)
