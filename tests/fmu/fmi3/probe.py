"""Calls an FMI 3.0 FMU the way a host may, one case per process (a crash is the process's
exit status, not the test run's); prints one JSON line: statuses, values, the log.

    python -m tests.fmu.fmi3.probe FMU_DIR CASE"""

import ctypes
import json
import sys

from fmpy import read_model_description
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64, fmi3ValueReference

LOG = []


def logger(env, status, category, message):
    LOG.append([status, (message or b"").decode("utf-8", "replace")])


def open_fmu(unzipped, mode=0, start=0.0):
    md = read_model_description(unzipped)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU3Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="probe")
    s.instantiate(loggingOn=True, logMessage=logger)
    s.enterInitializationMode(startTime=start)
    if "mode" in vr:
        s.setInt32([vr["mode"]], [mode])
    s.exitInitializationMode()
    return s, vr


def raw_get(s, vrs, n):
    v = (fmi3ValueReference * len(vrs))(*vrs)
    out = (ctypes.c_double * n)()
    status = s.dll.fmi3GetFloat64(s.component, v, len(vrs), out, n)
    return status, list(out)


def main(unzipped, case):
    out = {}
    if case == "short_list":  # fix 4
        s, vr = open_fmu(unzipped, 1)
        out["status"], out["values"] = raw_get(s, [vr["x"], vr["y"]], 2)
        out["after"] = raw_get(s, [vr["x"]], 1)[0]  # no Python error left over for the next call
    elif case == "not_a_number":
        s, vr = open_fmu(unzipped, 4)
        out["status"], out["values"] = raw_get(s, [vr["x"], vr["y"]], 2)
    elif case == "not_text":
        s, vr = open_fmu(unzipped, 3)
        v = (fmi3ValueReference * 1)(vr["s"])
        val = (ctypes.c_char_p * 1)()
        out["status"] = s.dll.fmi3GetString(s.component, v, 1, val, 1)
    elif case == "raises_twice":  # fix 2: the second call after an exception
        s, vr = open_fmu(unzipped, 2)
        out["status"] = [raw_get(s, [vr["x"]], 1)[0], raw_get(s, [vr["x"]], 1)[0]]
        s.fmi3FreeInstance(s.component)
    elif case == "big_reference":  # fix 3
        s, vr = open_fmu(unzipped)
        out["status"] = raw_get(s, [2 ** 31 + 3], 1)[0]
    elif case == "flags":  # fix 5
        s, vr = open_fmu(unzipped)
        flags = [fmi3Boolean(True) for _ in range(3)]
        last = fmi3Float64(-1.0)
        out["status"] = s.dll.fmi3DoStep(s.component, fmi3Float64(0.0), fmi3Float64(0.1), fmi3Boolean(True),
                                         *(ctypes.byref(f) for f in flags), ctypes.byref(last))
        out["flags"] = [f.value for f in flags]
        out["last"] = last.value
    elif case == "start_time":  # fix 6
        s, vr = open_fmu(unzipped, 0, start=5.0)
        out["seen"] = s.getFloat64([vr["seen"]])[0]
    elif case == "state_cycle":  # fix 7 (references) and 8 (size), then an exit (fix 1)
        s, vr = open_fmu(unzipped)
        state = s.getFMUState()
        before = sys.getrefcount(None)
        for _ in range(2000):
            s.setFMUState(state)
        out["grown"] = sys.getrefcount(None) - before
        n = ctypes.c_size_t()
        s.dll.fmi3SerializedFMUStateSize(s.component, state, ctypes.byref(n))
        buf = (ctypes.c_uint8 * (n.value + 64))()
        out["too_long"] = s.dll.fmi3SerializeFMUState(s.component, state, buf, n.value + 64)
        out["exact"] = s.dll.fmi3SerializeFMUState(s.component, state, buf, n.value)
        s.freeFMUState(state)
        s.terminate()
        s.freeInstance()
    out["log"] = LOG
    print(json.dumps(out), flush=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
