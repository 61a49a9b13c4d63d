"""pythonfmu's native library, compiled here from its published C++ sources with checked fixes.

pythonfmu 0.7.0's wheel ships its FMI 2.0 export library as a binary only. Its sources are kept
unchanged in ``fmus/pythonfmu_export`` (origin, commit and license in ``ORIGIN.md`` there). The
build checks their digest, applies the fixes below to a copy (each one a replacement that must
match exactly the stated number of times), and compiles that copy into the library every FMU
ships as ``binaries/linux64/<Model>_pythonfmu.so``, behind the loader of :mod:`fmus.native`.

The fixes:

1. **exit time** (the defect :mod:`fmus.native` describes): ``finalizePythonInterpreter``
   returns at once. The static ``pyState``'s own destructor already releases the interpreter
   guard; the ELF destructor's second release was a use after free.
2. **the cost of a call.** Every fmi2 call of the published library looks its Python method up
   by a C string (decoded and hashed at each call), builds each value reference and value with
   ``Py_BuildValue`` (a format string parsed per item) and builds three attribute names to read
   an empty log queue. Here method names are interned once, values are made with
   ``PyLong_FromUnsignedLong`` / ``PyFloat_FromDouble``, and an empty log queue returns at once.
   Which Python methods are called, with which arguments, in which order, is unchanged.
3. **a reference leak**: ``fmi2SetFMUstate`` dropped the result of ``_set_fmu_state`` without
   releasing it.

The library is compiled against Python's limited API of 3.11 (``Py_LIMITED_API``), so it runs
in any Python from 3.11 on, as the published binary does. It needs a C++17 compiler and the
building Python's headers; without them (or with ``FORMATION_PYTHONFMU_WRAPPER=shipped``) the
build ships pythonfmu's binary with fix 1 applied to its bytes (:func:`fmus.native.patch_linux_library`).
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
from pathlib import Path

from cosim_core import cbuild
from fmus.native import NativePatchError, check_portable, patch_linux_library

SOURCES = Path(__file__).resolve().parent / "pythonfmu_export"
# SHA-256 over (relative path, content) of every file under SOURCES/src, in sorted order
SOURCES_SHA256 = "6de4d96458fb3a7bb63aba8977a0f2cd7717f1b926176a1110a666b77851e602"
LIMITED_API = "0x030B0000"
ENV = "FORMATION_PYTHONFMU_WRAPPER"  # "source" (the default where it can be compiled) or "shipped"

_HELPERS = r'''using namespace pythonfmu;

// formation-cosim fix 2 (fmus/wrapper.py): a method name made once per call site, interned
#define PYFMU_NAME(s) ([]() { static PyObject* const name_ = PyUnicode_InternFromString(s); return name_; }())

namespace
{
PyObject* pyfmu_call_dd(PyObject* self, PyObject* name, double a, double b)
{
    PyObject* x = PyFloat_FromDouble(a);
    PyObject* y = PyFloat_FromDouble(b);
    PyObject* r = (x != nullptr && y != nullptr) ? PyObject_CallMethodObjArgs(self, name, x, y, nullptr) : nullptr;
    Py_XDECREF(x);
    Py_XDECREF(y);
    return r;
}
} // namespace
'''

# (file, pattern, replacement, times it must match, regex?)
FIXES = [
    # 1. exit time
    ("PySlaveInstance.cpp", "void finalizePythonInterpreter()\n{\n    pyState = nullptr;\n}",
     "void finalizePythonInterpreter()\n{\n    // formation-cosim fix 1 (fmus/wrapper.py): the static's destructor "
     "releases it\n}", 1, False),
    # 2. the cost of a call
    ("PySlaveInstance.cpp", "using namespace pythonfmu;\n", _HELPERS, 1, False),
    ("PySlaveInstance.cpp", r'PyObject_CallMethod\(pInstance_, "(\w+)", nullptr\)',
     r'PyObject_CallMethodObjArgs(pInstance_, PYFMU_NAME("\1"), nullptr)', 5, True),
    ("PySlaveInstance.cpp", r'PyObject_CallMethod\(pInstance_, "(\w+)", "O", (\w+)\)',
     r'PyObject_CallMethodObjArgs(pInstance_, PYFMU_NAME("\1"), \2, nullptr)', 4, True),
    ("PySlaveInstance.cpp", r'PyObject_CallMethod\(pInstance_, "(\w+)", "\((?:OO|O)\)", (\w+)(?:, (\w+))?\)',
     lambda m: f'PyObject_CallMethodObjArgs(pInstance_, PYFMU_NAME("{m[1]}"), {m[2]}, '
               f'{m[3] + ", " if m[3] else ""}nullptr)', 5, True),
    ("PySlaveInstance.cpp", 'PyObject_CallMethod(pInstance_, "do_step", "(dd)", currentTime, stepSize)',
     'pyfmu_call_dd(pInstance_, PYFMU_NAME("do_step"), currentTime, stepSize)', 1, False),
    ("PySlaveInstance.cpp", 'Py_BuildValue("i", vr[i])', "PyLong_FromUnsignedLong(vr[i])", 8, False),
    ("PySlaveInstance.cpp", 'Py_BuildValue("d", values[i])', "PyFloat_FromDouble(values[i])", 1, False),
    ("PySlaveInstance.cpp", 'Py_BuildValue("i", values[i])', "PyLong_FromLong(values[i])", 1, False),
    ("PySlaveInstance.cpp", '        clearLogStrBuffer();\n\n        PyObject* msgField',
     "        clearLogStrBuffer();\n"
     "        if (pMessages_ == nullptr || !PyList_Check(pMessages_) || PyList_Size(pMessages_) == 0) {\n"
     "            return; // formation-cosim fix 2: nothing to relay\n"
     "        }\n\n        PyObject* msgField", 1, False),
    # 3. the leak
    ("PySlaveInstance.cpp",
     '[_set_fmu_state] PyObject_CallMethod", gilState);\n            }\n            clearLogBuffer();',
     '[_set_fmu_state] PyObject_CallMethod", gilState);\n            }\n'
     '            Py_DECREF(f); // formation-cosim fix 3\n            clearLogBuffer();', 1, False),
]


def sources_digest(root: Path = SOURCES) -> str:
    h = hashlib.sha256()
    for f in sorted(p for p in (root / "src").rglob("*") if p.is_file()):
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes())
    return h.hexdigest()


def read_sources(root: Path, digest: str, what: str) -> dict[str, str]:
    """Relative path -> text of every file under ``root/src``, once their SHA-256 is ``digest``."""
    found = sources_digest(root)
    if found != digest:
        raise NativePatchError(f"{root}: the sources' SHA-256 {found} is not that of {what} ({digest}), on "
                               f"which the fixes were established")
    return {f.relative_to(root).as_posix(): f.read_bytes().decode("latin-1") for f in sorted((root / "src").rglob("*"))
            if f.is_file()}  # latin-1: every byte kept (a header has a \xa9)


def apply_fixes(files: dict, fixes, module: str) -> dict:
    """``files`` with each fix (file under src/pythonfmu or a path under src, pattern,
    replacement, times it must match, regex?) applied; a count that differs is an error."""
    for name, pattern, repl, times, regex in fixes:
        key = f"src/{name}" if "/" in name else f"src/pythonfmu/{name}"
        text = files[key]
        found = len(re.findall(pattern, text)) if regex else text.count(pattern)
        if found != times:
            raise NativePatchError(f"{key}: a fix of {module} matches {found} times, expected {times}: "
                                   f"{pattern if isinstance(pattern, str) else ''!r:.80}")
        files[key] = re.sub(pattern, repl, text) if regex else text.replace(pattern, repl)
    return files


def patched_sources(root: Path = SOURCES) -> dict[str, str]:
    """Relative path -> text of the sources with the fixes applied, each checked."""
    return apply_fixes(read_sources(root, SOURCES_SHA256, "pythonfmu 0.7.0's export library"), FIXES,
                       "fmus/wrapper.py")


def _compiler() -> str | None:
    return cbuild.compiler(cpp=True)


def _headers() -> str | None:
    return cbuild.python_headers()


def kind() -> str:
    """``source`` (compiled here) or ``shipped`` (pythonfmu's binary, fix 1 in its bytes)."""
    want = os.environ.get(ENV, "")
    if want not in ("", "source", "shipped"):
        raise NativePatchError(f"{ENV}={want!r}: expected 'source' or 'shipped'")
    if want == "shipped":
        return "shipped"
    if _compiler() and _headers():
        return "source"
    if want == "source":
        raise NativePatchError(f"{ENV}=source: compiling pythonfmu's library needs a C++ compiler (c++) and "
                               "Python's headers (Python.h; Debian: python3-dev)")
    return "shipped"


def _flags(inc: str) -> list:
    out = "libpythonfmu-export.so"
    # relative names only (cwd): no folder of this machine in the output
    return ["-std=c++17", "-O2", "-fPIC", "-shared", f"-DPy_LIMITED_API={LIMITED_API}", "-fno-ident", "-s", "-I", "src",
            "-I", inc, "-o", out, "src/pythonfmu/PySlaveInstance.cpp", "src/pythonfmu/fmi2.cpp", "-pthread",
            f"-Wl,-soname,{out}", "-Wl,--build-id=none"]


def _cache_key(cxx: str, inc: str, files: dict) -> str:
    return cbuild.key(cxx, inc, files, _flags(inc))


def _usable(data: bytes) -> bool:
    try:
        check_portable(data, "cached library")
        from fmus.native import _exports

        return has_exit_fix(data) and len(_exports(data)) == 34
    except Exception:  # a truncated or foreign file: compiled again
        return False


@functools.lru_cache(maxsize=1)
def compiled_library() -> bytes:
    """pythonfmu's library compiled from :func:`patched_sources`: once per machine (kept in
    ``$FORMATION_FMU_CACHE/../pythonfmu``, by default ``~/.cache/formation-cosim/pythonfmu``,
    under a key of everything that decides its bytes), once per process after that."""
    cxx, inc = _compiler(), _headers()
    if not cxx or not inc:
        raise NativePatchError("compiling pythonfmu's library needs a C++ compiler (c++) and Python's headers")
    files = patched_sources()
    return compile_cached("pythonfmu", f"libpythonfmu-export-{_cache_key(cxx, inc, files)}.so", cxx, files,
                          _flags(inc), "libpythonfmu-export.so", "pythonfmu's library (fmus/wrapper.py)", _usable)


def compile_cached(folder: str, name: str, cxx: str, files: dict, flags: list, out: str, label: str, usable) -> bytes:
    """A library compiled from ``files`` with ``flags``, kept as ``name`` in the cache folder
    ``folder`` (a cached file ``usable`` rejects is compiled again)."""
    cached = cbuild.cache_dir(folder) / name
    try:
        data = cached.read_bytes()
        if usable(data):
            return data
    except OSError:
        pass
    try:
        data = cbuild.compile_files(cxx, files, flags, out, label)
    except cbuild.CompileError as exc:
        raise NativePatchError(str(exc)) from None
    check_portable(data, out)
    cbuild.store(cached, data)
    return data


def library(shipped: bytes, where: str) -> bytes:
    """The pythonfmu library an FMU ships in place of ``shipped`` (the wheel's binary)."""
    if kind() == "source":
        return compiled_library()
    return patch_linux_library(shipped, where)


def has_exit_fix(data: bytes) -> bool:
    """Fix 1 is in the library: ``finalizePythonInterpreter`` returns at once (``ret``, after
    ``endbr64`` where the compiler puts one)."""
    from fmus.native import SYMBOL, _symbol_offset

    off, _ = _symbol_offset(data, SYMBOL)
    return data[off] == 0xC3 or data[off:off + 5] == bytes.fromhex("f30f1efac3")
