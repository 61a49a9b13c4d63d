"""pythonfmu3's native library (FMI 3.0), compiled here from the C++ sources its wheel ships,
with checked fixes.

pythonfmu3 0.3.4's wheel ships its export library as binaries and, next to them, the sources
(``pythonfmu3/pythonfmu-export/src``). They are kept unchanged in ``fmus/pythonfmu3_export``
(origin and license in ``ORIGIN.md`` there). The build checks their digest, applies the fixes
below to a copy (each a replacement that must match exactly the stated number of times, as
:mod:`fmus.wrapper` does for pythonfmu) and compiles the copy into the library each FMI 3.0
FMU ships as ``binaries/x86_64-linux/<Model>.so``.

The fixes, each read in the sources and each tested (``tests/fmu/test_fmi3_fmus.py``):

1. **exit time**: ``finalizePythonInterpreter``, run by the library's ELF destructor, assigns
   to the static ``pyState`` that the C++ runtime may already have destroyed (the FMI 2.0
   library's defect, fix 1 of :mod:`fmus.wrapper`): it returns at once, the static's own
   destructor releases the interpreter guard.
2. **exceptions**: ``cleanPyObject`` (run on every Python exception) released the class, the
   instance and its log queue and left the pointers set: the host's next call, and the
   destructor, used freed objects. They are cleared (``Py_CLEAR``), so a later call fails with
   a Python error instead. ``handle_py_exception`` with no Python error set returned, and its
   caller went on with a NULL result: it now fails the call.
3. **references**: value references were made with ``Py_BuildValue("i")`` (signed: a reference
   above 2^31 - 1 became negative); they are unsigned (``PyLong_FromUnsignedLong``).
4. **getters**: what a ``get_*`` method returned was read as a list of ``nValues`` items
   without a check (a short list, or not a list, read NULL items; a String item that was not
   text crashed in ``PyBytes_AsString``), and a failed conversion left a Python error set for
   the next call. The list, its length and each String item are checked, a failed conversion
   fails the call (fmi3Fatal, with a message naming the call), and ``GetUInt64`` releases the
   ``value`` attribute it reads.
5. **doStep's flags**: ``fmi3DoStep`` never wrote ``eventHandlingNeeded`` and ``earlyReturn``,
   and wrote ``terminateSimulation`` only when the result had that attribute: a host read
   whatever its variables held. All three are false unless the slave says otherwise.
6. **the start time**: ``fmi3EnterInitializationMode`` dropped its ``startTime``; the slave's
   ``setup_experiment`` was never called. It is called with the start time first.
7. **references held**: ``fmi3SetFMUState`` dropped the result of ``_set_fmu_state`` without
   releasing it; the log relay never released the four attributes it reads of each message.
8. **the serialized state**: ``fmi3SerializeFMUState`` copied ``size`` bytes from the
   slave's bytes without checking that they are that long; a size that differs fails the call.
9. **the cost of a call** (fix 2 of :mod:`fmus.wrapper`): every call looked its Python method
   up by a C string and built its values with ``Py_BuildValue``, and built four attribute
   names to read an empty log queue. Method names are interned once, values made with
   ``PyFloat_FromDouble``, and an empty log queue returns at once; the same Python methods are
   called with the same arguments.
"""

from __future__ import annotations

import functools
from pathlib import Path

from cosim_core import cbuild
from fmus import wrapper
from fmus.native import NativePatchError, check_portable

SOURCES = Path(__file__).resolve().parent / "pythonfmu3_export"
# SHA-256 over (relative path, content) of every file under SOURCES/src, in sorted order
SOURCES_SHA256 = "541052a560727b78b1e174ebb11f74aa64ae56cd54c545112dab4c88f7d7c979"
LIBRARY = "libpythonfmu3-export.so"
N_EXPORTS = 75  # the fmi3 functions the library defines

_HELPERS = r'''namespace pythonfmu
{

// formation-cosim fix 9 (fmus/wrapper3.py): a method name made once per call site, interned
#define PYFMU_NAME(s) ([]() { static PyObject* const name_ = PyUnicode_InternFromString(s); return name_; }())

inline PyObject* pyfmu_call_dd(PyObject* self, PyObject* name, double a, double b)
{
    PyObject* x = PyFloat_FromDouble(a);
    PyObject* y = PyFloat_FromDouble(b);
    PyObject* r = (x != nullptr && y != nullptr) ? PyObject_CallMethodObjArgs(self, name, x, y, nullptr) : nullptr;
    Py_XDECREF(x);
    Py_XDECREF(y);
    return r;
}

// formation-cosim fix 4 (fmus/wrapper3.py): what a get_* method returned, checked before it is read
inline void pyfmu_check_values(PyObject* refs, std::size_t n, bool text, const char* what, PyGILState_STATE gilState)
{
    std::string why;
    if (!PyList_Check(refs)) {
        why = "did not return a list";
    } else if (PyList_Size(refs) != static_cast<Py_ssize_t>(n)) {
        why = "returned " + std::to_string(PyList_Size(refs)) + " values for " + std::to_string(n);
    } else if (text) {
        for (std::size_t i = 0; i < n; i++) {
            if (!PyUnicode_Check(PyList_GetItem(refs, static_cast<Py_ssize_t>(i)))) {
                why = "returned a value that is not text";
                break;
            }
        }
    }
    if (why.empty()) return;
    Py_DECREF(refs);
    PyGILState_Release(gilState);
    throw cppfmu::FatalError((std::string(what) + ": the slave " + why).c_str());
}

inline void pyfmu_check_converted(PyObject* refs, const char* what, PyGILState_STATE gilState)
{
    if (PyErr_Occurred() == nullptr) return;
    PyErr_Clear();
    Py_DECREF(refs);
    PyGILState_Release(gilState);
    throw cppfmu::FatalError((std::string(what) + ": a value the slave returned does not convert to the "
                              "variable's type").c_str());
}
'''

# (file under src/pythonfmu or a path under src, pattern, replacement, times it must match, regex?)
FIXES = [
    # 1. exit time
    ("PySlaveInstance.cpp", "    void finalizePythonInterpreter()\n    {\n        pyState = nullptr;\n    }",
     "    void finalizePythonInterpreter()\n    {\n        // formation-cosim fix 1 (fmus/wrapper3.py): the static's "
     "destructor releases it\n    }", 1, False),
    # 2. exceptions
    ("PySlaveInstance.hpp",
     "        Py_XDECREF(pClass_);\n        Py_XDECREF(pInstance_);\n        Py_XDECREF(pMessages_);",
     "        // formation-cosim fix 2 (fmus/wrapper3.py): released and cleared, never used again\n"
     "        auto self = const_cast<PySlaveInstance*>(this);\n        Py_CLEAR(self->pClass_);\n"
     "        Py_CLEAR(self->pInstance_);\n        Py_CLEAR(self->pMessages_);", 1, False),
    ("PySlaveInstance.cpp", "        auto msg = oss.str();\n        throw cppfmu::FatalError(msg.c_str());\n    }\n}",
     "        auto msg = oss.str();\n        throw cppfmu::FatalError(msg.c_str());\n    }\n"
     "    // formation-cosim fix 2 (fmus/wrapper3.py): a NULL result without a Python error fails too\n"
     "    PyGILState_Release(gilState);\n"
     "    throw cppfmu::FatalError((what + \": no result and no Python error\").c_str());\n}",
     1, False),
    # 3. references
    ("PySlaveInstance.cpp", 'Py_BuildValue("i", vr[i])', "PyLong_FromUnsignedLong(vr[i])", 12, False),
    # 4. getters
    ("PySlaveInstance.cpp", "namespace pythonfmu\n{\n", _HELPERS, 1, False),
    ("PySlaveInstance.cpp",
     r'(handle_py_exception\("\[get(\w+)\] PyObject_CallMethod", gilState\);\n        \}\n)\n',
     lambda m: f'{m[1]}        pyfmu_check_values(refs, nValues, {"true" if m[2] == "String" else "false"}, '
               f'"fmi3Get{m[2]}", gilState);\n\n', 6, True),
    ("PySlaveInstance.cpp", r'(\n        \}\n\n?        Py_DECREF\(refs\);\n        clearLogBuffer\(\);)',
     lambda m: '\n        }\n        pyfmu_check_converted(refs, "a get call", gilState);\n'
               '        Py_DECREF(refs);\n        clearLogBuffer();', 6, True),
    ("PySlaveInstance.cpp",
     "                values[i] = static_cast<cppfmu::FMIUInt64>(PyLong_AsUnsignedLongLong(value));\n            }\n",
     "                values[i] = static_cast<cppfmu::FMIUInt64>(PyLong_AsUnsignedLongLong(value));\n"
     "            }\n            Py_XDECREF(value); // formation-cosim fix 4\n", 1, False),
    # 5. doStep's flags
    ("cppfmu/fmi_functions.cpp", "        double endTime = currentCommunicationPoint;\n",
     "        double endTime = currentCommunicationPoint;\n"
     "        // formation-cosim fix 5 (fmus/wrapper3.py): every flag written, false unless the slave says so\n"
     "        *eventHandlingNeeded = fmi3False;\n        *terminateSimulation = fmi3False;\n"
     "        *earlyReturn = fmi3False;\n", 1, False),
    # 6. the start time
    ("cppfmu/fmi_functions.cpp",
     "fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean, fmi3Float64, fmi3Float64, fmi3Boolean, "
     "fmi3Float64)\n{\n    const auto component = reinterpret_cast<Component*>(c);\n    try {\n",
     "fmi3Status fmi3EnterInitializationMode(fmi3Instance c, fmi3Boolean toleranceDefined, fmi3Float64 tolerance, "
     "fmi3Float64 startTime, fmi3Boolean stopTimeDefined, fmi3Float64 stopTime)\n{\n"
     "    const auto component = reinterpret_cast<Component*>(c);\n    try {\n"
     "        // formation-cosim fix 6 (fmus/wrapper3.py): the slave is told the start time\n"
     "        component->slave->SetupExperiment(toleranceDefined, tolerance, startTime, stopTimeDefined, stopTime);\n",
     1, False),
    # 7. references held
    ("PySlaveInstance.cpp",
     '[_set_fmu_state] PyObject_CallMethod", gilState);\n        }\n        clearLogBuffer();',
     '[_set_fmu_state] PyObject_CallMethod", gilState);\n        }\n'
     '        Py_DECREF(f); // formation-cosim fix 7\n        clearLogBuffer();', 1, False),
    ("PySlaveInstance.cpp",
     "                const_cast<cppfmu::Logger&>(logger_).Log(statusValue, categoryStr, msgStr);\n            }\n",
     "                const_cast<cppfmu::Logger&>(logger_).Log(statusValue, categoryStr, msgStr);\n            }\n"
     "            Py_XDECREF(debugAttr); // formation-cosim fix 7\n            Py_XDECREF(msgAttr);\n"
     "            Py_XDECREF(categoryAttr);\n            Py_XDECREF(statusAttr);\n", 1, False),
    # 9. the cost of a call
    ("PySlaveInstance.cpp", r'PyObject_CallMethod\(pInstance_, "(\w+)", nullptr\)',
     r'PyObject_CallMethodObjArgs(pInstance_, PYFMU_NAME("\1"), nullptr)', 11, True),
    ("PySlaveInstance.cpp", r'PyObject_CallMethod\(pInstance_, "(\w+)", "O", (\w+)\)',
     r'PyObject_CallMethodObjArgs(pInstance_, PYFMU_NAME("\1"), \2, nullptr)', 6, True),
    ("PySlaveInstance.cpp", r'PyObject_CallMethod\(pInstance_, "(\w+)", "\(OO\)", vrs, refs\)',
     r'PyObject_CallMethodObjArgs(pInstance_, PYFMU_NAME("\1"), vrs, refs, nullptr)', 6, True),
    ("PySlaveInstance.cpp", 'PyObject_CallMethod(pInstance_, "do_step", "(dd)", currentTime, stepSize)',
     'pyfmu_call_dd(pInstance_, PYFMU_NAME("do_step"), currentTime, stepSize)', 1, False),
    ("PySlaveInstance.cpp", 'Py_BuildValue("d", values[i])', "PyFloat_FromDouble(values[i])", 1, False),
    ("PySlaveInstance.cpp", "    clearLogStrBuffer();\n\n    PyObject* debugField",
     "    clearLogStrBuffer();\n"
     "    if (pMessages_ == nullptr || !PyList_Check(pMessages_) || PyList_Size(pMessages_) == 0) {\n"
     "        return; // formation-cosim fix 9: nothing to relay\n    }\n\n    PyObject* debugField", 1, False),
    # 8. the serialized state
    ("PySlaveInstance.cpp",
     '            handle_py_exception("[SerializeFMUstate] PyBytes_AsString", gilState);\n        }\n',
     '            handle_py_exception("[SerializeFMUstate] PyBytes_AsString", gilState);\n        }\n'
     "        if (static_cast<size_t>(PyBytes_Size(pyStateBytes)) != size) { // formation-cosim fix 8\n"
     "            Py_DECREF(pyStateBytes);\n            PyGILState_Release(gilState);\n"
     '            throw cppfmu::FatalError("fmi3SerializeFMUState: the size is not that of the state");\n'
     "        }\n", 1, False),
]


def patched_sources(root: Path = SOURCES) -> dict[str, str]:
    """Relative path -> text of the sources with the fixes applied, each checked."""
    return wrapper.apply_fixes(wrapper.read_sources(root, SOURCES_SHA256, "pythonfmu3 0.3.4's export library"),
                               FIXES, "fmus/wrapper3.py")


def _flags(inc: str) -> list:
    # relative names only (cwd): no folder of this machine in the output
    return ["-std=c++17", "-O2", "-fPIC", "-shared", f"-DPy_LIMITED_API={wrapper.LIMITED_API}", "-fno-ident", "-s",
            "-Wno-deprecated-declarations", "-I", "src", "-I", inc, "-o", LIBRARY,
            "src/pythonfmu/PySlaveInstance.cpp", "src/cppfmu/cppfmu_cs.cpp", "src/cppfmu/fmi_functions.cpp",
            "-pthread", f"-Wl,-soname,{LIBRARY}", "-Wl,--build-id=none"]


def exports(data: bytes) -> set[str]:
    from fmus.native import _functions

    return {fn.decode() for fn, _, _ in _functions(data) if fn.startswith(b"fmi3")}


def _usable(data: bytes) -> bool:
    try:
        check_portable(data, "cached library")
        return len(exports(data)) == N_EXPORTS
    except Exception:  # a truncated or foreign file: compiled again
        return False


@functools.lru_cache(maxsize=1)
def compiled_library() -> bytes:
    """pythonfmu3's library compiled from :func:`patched_sources`: once per machine (in the
    cache folder ``pythonfmu3`` beside pythonfmu's, under a key of everything that decides its
    bytes), once per process after that."""
    cxx, inc = cbuild.compiler(cpp=True), cbuild.python_headers()
    if not cxx or not inc:
        raise NativePatchError("an FMI 3.0 build compiles pythonfmu3's library: it needs a C++ compiler (c++) and "
                               "Python's headers (Python.h; Debian: python3-dev)")
    files = patched_sources()
    key = cbuild.key(cxx, inc, files, _flags(inc))
    return wrapper.compile_cached("pythonfmu3", f"libpythonfmu3-export-{key}.so", cxx, files, _flags(inc), LIBRARY,
                                  "pythonfmu3's library (fmus/wrapper3.py)", _usable)
