"""The leader on two simulated ODrives (firmware-like, :mod:`bridges.odrive.sim`) on a virtual
bus, in this process: prints one JSON line with the run's outcome and what the drives saw.

    python tests/bridges/odrive_run.py --stop 60 --record run.log [--fault-at 3] [--stuck-idle 1]

Used by tests/bridges/test_odrive.py, which also sends this process SIGINT mid-run.
"""

import argparse
import json
import sys
import uuid
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

X0 = (-0.3, 0.2, 0.05, 0.0, 0.0)


def run(fmu_dir, stop, record=None, firmware="0.6.10", encoder="cyclic", fault_at=None, fault_node=None,
        stuck_idle=None, gear_ratio=1.0, direction=(1, 1), torque_limit=None, started=None, replay=None,
        progress=None):
    """(result or the setup error, the simulated pair, the recorded columns)."""
    import can

    from bridges.odrive import ODriveWheels, SimulatedODrivePair
    from cosim_core.component import LocalFMU
    from cosim_core.master import Master
    from orchestrator.model.formation import leader_pair_system

    s = leader_pair_system(fmu_dir, dict(zip(("init.x", "init.y", "init.theta"), X0)), {"init.theta_R": 0.0})
    comps = {n: LocalFMU(n, c.source) for n, c in s.components.items()}
    rec = [("plant", "pose.x"), ("plant", "pose.y"), ("ctrl", "track.e_norm")]
    sim = None
    if replay:  # the recorded frames stand in for the drives
        s.components["plant"].remote = {"transport": "odrive", "replay": str(replay), "firmware": firmware,
                                        "lockstep": True,
                                        **({"torque_limit": torque_limit} if torque_limit is not None else {})}
        comps["plant"] = ODriveWheels("plant", s.components["plant"])
    elif firmware:
        chan = f"odrive-{uuid.uuid4().hex[:8]}"
        sim = SimulatedODrivePair(can.Bus(interface="virtual", channel=chan), x0=X0, firmware=firmware,
                                  encoder=encoder, fault_at=fault_at, fault_node=fault_node, stuck_idle=stuck_idle,
                                  gear_ratio=gear_ratio, direction=direction, clock="lockstep")
        remote = {"transport": "odrive", "interface": "virtual", "channel": chan, "firmware": firmware,
                  "encoder": encoder, "lockstep": True, "gear_ratio": gear_ratio, "direction": list(direction)}
        if torque_limit is not None:
            remote["torque_limit"] = torque_limit
        if record:
            remote["record"] = str(record)
        s.components["plant"].remote = remote
        comps["plant"] = ODriveWheels("plant", s.components["plant"])
    m = Master(s, comps, 0.01, 0.0, stop, record=rec)
    try:
        try:
            m.setup()
        except Exception as exc:
            return exc, sim, m
        if started:
            started()
        return m.run(progress), sim, m
    finally:
        m.terminate()
        if sim:
            sim.close()


def main():
    import os
    import signal

    from orchestrator.run.runner import ensure_fmus

    ap = argparse.ArgumentParser()
    ap.add_argument("--stop", type=float, default=60.0)
    ap.add_argument("--record")
    ap.add_argument("--fmus")
    ap.add_argument("--fault-at", type=float)
    args = ap.parse_args()
    fmu_dir = ensure_fmus(args.fmus)
    res, sim, m = run(fmu_dir, args.stop, args.record, fault_at=args.fault_at,
                      started=lambda: print("RUNNING", os.getpid(), flush=True),
                      progress=lambda k, n: print("STEP", k, flush=True))  # every 100 steps
    err = res if isinstance(res, Exception) else res.error
    out = {"error": None if err is None else f"{type(err).__name__}: {err}",
           "steps": sim.steps, "t": sim.t, "states": {n: a.state for n, a in sim.axes.items()},
           "torques": {n: a.torque for n, a in sim.axes.items()}, "rejected": sim.rejected,
           "applied_last": sim.applied[-1] if sim.applied else None}
    print(json.dumps(out), flush=True)
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    return 0


if __name__ == "__main__":
    sys.exit(main())
