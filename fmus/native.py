"""The one change this project makes to pythonfmu's native library, checked at build time.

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
"""

from __future__ import annotations

import hashlib
import struct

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
