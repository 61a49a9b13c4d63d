"""A master started before the other side: each run starts when the other side comes up, and
a side that never comes up ends the run with one line within ``start_timeout``.

    python scripts/late_start.py [--delay 20] [--start-timeout 30] [--never 5] [--stop 2] [--only can,odrive]

For each side, the master (`formation run SCENARIO.toml`, its own process) starts first; the
other side, each its own process, ``--delay`` seconds later:

- ``zenoh``: F1's controller-observer behind `formation serve --zenoh` (TCP on loopback);
- ``can``: the same as a CAN node, `formation serve --can` on udp_multicast;
- ``gateway``: that node on a bus reached through `formation can-gateway` (Zenoh), both late;
- ``odrive``: the leader's plant on two simulated ODrives (`python -m bridges.odrive.sim`);
- ``cia402``: the same on two simulated CiA 402 drives (`python -m bridges.cia402.sim`).

Then each master again with ``start_timeout = --never`` and no other side. The CAN sides need
udp_multicast across processes: run as root, the script runs itself in a network namespace it
creates (loopback with multicast) and deletes. One JSON line per case, then a summary line;
exit 0 when every case did what it should.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from scripts.netns import in_namespace  # noqa: E402

SIDES = ("zenoh", "can", "gateway", "odrive", "cia402")
GROUPS = {"can": "239.74.163.11", "gateway": "239.74.163.12", "odrive": "239.74.163.13", "cia402": "239.74.163.14"}
X0 = (0.0, 0.0, 0.0, 0.0, 0.0)  # the simulated robot starts where the formation's leader does


def _toml(value) -> str:
    return json.dumps(value) if not isinstance(value, bool) else str(value).lower()


def scenario(path: Path, side: str, port: int, stop: float, start_timeout: float) -> Path:
    """The attack-free formation with one remote component for ``side``."""
    if side == "zenoh":
        comp, opts = "f1.ctrl", {"transport": "zenoh", "connect": f"tcp/127.0.0.1:{port}", "system": "late"}
    elif side == "can":
        comp, opts = "f1.ctrl", {"transport": "can", "interface": "udp_multicast", "channel": GROUPS[side],
                                 "signals": "used"}
    elif side == "gateway":
        comp, opts = "f1.ctrl", {"transport": "can", "interface": "zenoh", "channel": f"late/can0@tcp/127.0.0.1:{port}",
                                 "signals": "used", "timeout": 2.0}
    else:
        comp, opts = "leader.plant", {"transport": side, "interface": "udp_multicast", "channel": GROUPS[side],
                                      "timeout": 2.0}
        # start-up is what this shows: the drives' master-loss timeouts at 1 s, so that a master
        # stalled by a loaded machine does not trip them mid-run
        opts["watchdog_timeout" if side == "odrive" else "heartbeat_timeout"] = 1.0
    opts["start_timeout"] = start_timeout
    # drives run on their own clock: the run is paced to the wall clock, as with real drives
    pace = ["realtime = 1.0"] if side in ("odrive", "cia402") else []
    lines = [f'name = "late_{side}"', f'title = "{side} side started after the master"', "", "[run]",
             f"stop = {stop}", *pace, "", f'[remote."{comp}"]'] + [f"{k} = {_toml(v)}" for k, v in opts.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def side_commands(side: str, port: int, plan: Path, fmus: str) -> list:
    """The other side's processes, in start order."""
    cli = [sys.executable, "-m", "orchestrator.cli"]
    node = cli + ["serve", "--can", "--interface", "udp_multicast", "--channel", GROUPS.get(side, ""), "--scenario",
                  str(plan), "--signals", "used", "--fmus", fmus, "f1.ctrl=FollowerController"]
    if side == "zenoh":
        return [cli + ["serve", "--zenoh", "--listen", f"tcp/127.0.0.1:{port}", "--system", "late", "--fmus", fmus,
                       "f1.ctrl=FollowerController"]]
    if side == "can":
        return [node]
    if side == "gateway":
        return [cli + ["can-gateway", "--interface", "udp_multicast", "--channel", GROUPS[side], "--key", "late/can0",
                       "--listen", f"tcp/127.0.0.1:{port}"], node]
    return [[sys.executable, "-m", f"bridges.{side}.sim", "--interface", "udp_multicast", "--channel", GROUPS[side],
             "--x0", *map(str, X0)]]


def run_case(side, work: Path, fmus, delay, start_timeout, stop) -> dict:
    from bridges.common import free_port

    port = free_port()
    name = f"{side}_{'late' if delay is not None else 'never'}"
    scen = scenario(work / f"{name}.toml", side, port, stop, start_timeout)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    master = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(scen), "--out", str(work / name),
                               "--fmus", fmus, "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env=env, cwd=ROOT)
    others, side_up = [], None
    try:
        if delay is not None:
            time.sleep(delay)  # the experiment: the other side is switched on this much later
            side_up = time.monotonic() - t0
            for cmd in side_commands(side, port, scen, fmus):
                others.append(subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                                               cwd=ROOT))
        out, err = master.communicate(timeout=start_timeout + delay + 600 if delay else start_timeout + 600)
    finally:
        if master.poll() is None:
            master.kill()
            out, err = master.communicate()
        for p in reversed(others):
            p.terminate()
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
    wall = time.monotonic() - t0
    lines = [ln for ln in (out + err).splitlines() if ln.strip()]
    summary = work / name / f"late_{side}" / "summary.json"
    res = {"side": side, "case": "late" if delay is not None else "never", "exit": master.returncode,
           "master_wall_s": round(wall, 2), "lines": lines[-3:]}
    if delay is not None:
        res |= {"side_started_at_s": round(side_up, 2), "summary": summary.is_file()}
        res["ok"] = master.returncode == 0 and summary.is_file() and wall > side_up
    else:
        res["start_timeout_s"] = start_timeout
        res["ok"] = (master.returncode == 1 and len(lines) == 1 and "never answered" in lines[0]
                     and start_timeout <= wall)
    return res


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--delay", type=float, default=20.0, help="seconds between the master's start and the other side's")
    ap.add_argument("--start-timeout", type=float, default=30.0)
    ap.add_argument("--never", type=float, default=5.0, help="start_timeout of the runs whose other side never starts")
    ap.add_argument("--stop", type=float, default=2.0, help="simulated seconds of each run")
    ap.add_argument("--only", default=",".join(SIDES))
    ap.add_argument("--fmus")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    sides = [s for s in a.only.split(",") if s]
    bad = [s for s in sides if s not in SIDES]
    if bad:
        print(f"late_start: unknown side {bad[0]!r} (one of {', '.join(SIDES)})", file=sys.stderr)
        return 2
    if not a.inside and any(s != "zenoh" for s in sides):
        if os.geteuid() != 0 or shutil.which("ip") is None:
            print("late_start: the CAN sides run in a network namespace: needs root and iproute2", file=sys.stderr)
            return 2
        return in_namespace(__file__, argv)
    from orchestrator.run.runner import ensure_fmus

    fmus = str(ensure_fmus(a.fmus))
    results = []
    with tempfile.TemporaryDirectory(prefix="late_start_") as td:
        for side in sides:
            for delay, timeout in ((a.delay, a.start_timeout), (None, a.never)):
                r = run_case(side, Path(td), fmus, delay, timeout, a.stop)
                print(json.dumps(r), flush=True)
                results.append(r)
    ok = all(r["ok"] for r in results)
    print(json.dumps({"ok": ok, "cases": len(results), "failed": [f"{r['side']}/{r['case']}" for r in results
                                                                 if not r["ok"]]}), flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
