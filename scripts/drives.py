"""Real drives on their own clock: the leader's wheels on free-running simulated drives, each
pair its own process, the master `formation run` paced to the wall clock.

    python scripts/drives.py [--stop 150] [--onset 90] [--only fresh,loss,faults] [--drives odrive,cia402]

- ``fresh``: paper1_case1 (FDI) and paper2_covert1 (covert) with the leader's plant on the
  drives, estimates every 10 ms and every 2 ms (ODrive), against the all-FMU run of the same
  scenario: sample age p50/p99/max, deadline overruns, the leader's tracking error, the
  attack-free residual floor (no alarm before onset), each alarm's delay after onset;
- ``loss``: the master SIGKILLed mid-run; a logger process records the bus; the time from the
  master's last frame to each drive reporting zero torque (ODrive: heartbeat IDLE with
  WATCHDOG_TIMER_EXPIRED; CiA 402: EMCY heartbeat error after its consumer timeout);
- ``faults``: a drive whose heartbeat stops and a bus-off, each stopping the run with one line,
  the results up to then kept.

``--stop``/``--onset`` shorten the runs (the scenario's attack onset moves; CI runs a short
version). Runs itself in a network namespace (python-can udp_multicast between processes;
root). One JSON line per case, then a summary line; exit 0 when every case held.
"""

import argparse
import csv
import json
import signal
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from scripts.netns import available, in_namespace  # noqa: E402

GROUP = {"odrive": "239.74.164.21", "cia402": "239.74.164.22"}
X0 = (0.0, 0.0, 0.0, 0.0, 0.0)  # the leader's initial state in the formation scenarios
H = 0.01  # the scenarios' step


def _v(value) -> str:
    return json.dumps(value) if not isinstance(value, bool) else str(value).lower()


def scenario(path: Path, base: str, stop: float, onset: float | None, remote: dict | None) -> Path:
    """``base`` (a packaged scenario) with its stop, its attack onsets moved to ``onset``, paced
    to the wall clock, the leader's plant on ``remote``."""
    doc = tomllib.loads((ROOT / "orchestrator" / "scenarios" / f"{base}.toml").read_text())
    lines = [f'name = "{path.stem}"', f'title = "{doc["title"]} (leader on drives)"', "", "[run]"]
    run = {**doc.get("run", {}), "stop": stop, **({"realtime": 1.0} if remote else {})}
    lines += [f"{k} = {_v(v)}" for k, v in run.items()]
    for a in doc.get("attack", []):
        a = dict(a)
        if onset is not None:
            shift = onset - a["onset"]
            a["onset"] = onset
            if "sensor_onset" in a:
                a["sensor_onset"] += shift
        lines += ["", "[[attack]]"] + [f"{k} = {_v(v)}" for k, v in a.items()]
    if remote:
        lines += ["", '[remote."leader.plant"]'] + [f"{k} = {_v(v)}" for k, v in remote.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def sim_command(drive: str, *extra) -> list:
    return [sys.executable, "-m", f"bridges.{drive}.sim", "--interface", "udp_multicast", "--channel", GROUP[drive],
            "--x0", *map(str, X0), *extra]


def remote_of(drive: str, **kw) -> dict:
    return {"transport": drive, "interface": "udp_multicast", "channel": GROUP[drive], "timeout": 2.0, **kw}


def formation_run(scen: Path, out: Path, fmus: str, timeout: float):
    proc = subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(scen), "--out", str(out), "--fmus",
                           fmus, "-q"], capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    d = out / scen.stem
    summary = json.loads((d / "summary.json").read_text()) if (d / "summary.json").is_file() else None
    return proc, summary, d


def columns(folder: Path, names) -> dict:
    with open(folder / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    head = rows[0]
    return {n: [float(r[head.index(n)]) for r in rows[1:]] for n in names}


def started(procs, drive):
    """Each simulated pair printed its ready line."""
    for p in procs:
        line = p.stdout.readline()
        if f"{drive} sim:" not in line:
            raise RuntimeError(f"the {drive} sim did not start: {line!r} {p.stderr.read()[-500:] if p.stderr else ''}")


def stop_all(procs):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()


def fresh(drive, base, rate, a, work, fmus, ref) -> dict:
    rtr = rate == "rtr"  # estimates asked for (RTR) at the read, not sent on the drive's clock
    extra = (["--encoder", "request"] if rtr else ["--encoder-rate-ms", str(rate)]) if drive == "odrive" else []
    if drive == "odrive" and a.phase_ms is not None and not rtr:
        extra += ["--encoder-phase-ms", str(a.phase_ms)]
    # the master-loss timeouts at 0.5 s here (the loss case checks the 0.2 s default): a loaded
    # machine that stalls this master for 0.2 s must not end a run about freshness
    loss_kw = {"watchdog_timeout": 0.5} if drive == "odrive" else {"heartbeat_timeout": 0.5}
    remote = remote_of(drive, **({"encoder": "request"} if rtr else {}), **loss_kw)
    scen = scenario(work / f"{base}_{drive}_{rate}.toml", base, a.stop, a.onset, remote)
    sim = subprocess.Popen(sim_command(drive, *extra), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           cwd=ROOT)
    try:
        started([sim], drive)
        proc, summary, d = formation_run(scen, work / "out", fmus, a.stop * 3 + 300)
    finally:
        stop_all([sim])
    res = {"case": "fresh", "drive": drive, "scenario": base, "rate_ms": rate if drive == "odrive" else None,
           "exit": proc.returncode, "error": (summary or {}).get("error") if summary else proc.stderr.strip()[-300:],
           "warnings": [ln for ln in proc.stderr.splitlines() if ln.startswith("WARNING")][:5]}
    if summary is None or summary.get("status") != "ok" or "stats" not in summary:
        return res | {"ok": False}
    st = summary["stats"]["remote"]["leader.plant"]
    lead, ref_lead = summary["robots"]["leader"], ref["summary"]["robots"]["leader"]
    got = columns(d, ["leader.plant.pose.x", "leader.plant.pose.y"])
    n = min(len(got["leader.plant.pose.x"]), len(ref["pose"]["leader.plant.pose.x"]))
    dev = max(abs(got[k][i] - ref["pose"][k][i]) for k in got for i in range(n))
    ages = {k: v for k, v in st.items() if k.startswith("age_ms_")}
    worst = max(v["max"] for v in ages.values())
    onset = summary["onset"]
    delay = lead["detection_delay"] if base.startswith("paper1") else lead["aux_detection_delay"]
    ref_delay = ref_lead["detection_delay"] if base.startswith("paper1") else ref_lead["aux_detection_delay"]
    early = [r for r, i in summary["robots"].items() if (i["alarm_time"] is not None and i["alarm_time"] < onset)
             or (i["aux_alarm_time"] is not None and i["aux_alarm_time"] < onset)]
    overruns = summary["stats"].get("realtime", {}).get("overruns")
    res |= {"ages_ms": ages, "stale_samples": st["stale_samples"], "overruns": overruns,
            "leader_pose_dev_vs_all_fmu_m": round(dev, 5),
            "leader_tracking_last20_m": round(lead["mean_tracking_error_last_20s"], 5),
            "all_fmu_tracking_last20_m": round(ref_lead["mean_tracking_error_last_20s"], 5),
            "residual_floor_before_onset": lead["residual_peak_before_onset"],
            "all_fmu_floor_before_onset": ref_lead["residual_peak_before_onset"], "false_alarms": early,
            "alarm_delay_s": delay, "all_fmu_alarm_delay_s": ref_delay,
            "leader_alarm_times": [lead["alarm_time"], lead["aux_alarm_time"]],
            "aux_peak_after_arm": lead["aux_residual_peak"], "all_fmu_aux_peak": ref_lead["aux_residual_peak"]}
    if drive == "cia402":
        res["sync_to_pdo_ms"] = st.get("sync_to_pdo_ms")
    res["ok"] = (summary["status"] == "ok" and worst < 2 * H * 1e3 and not early and delay is not None
                 and delay <= 0.1 + 1e-9)
    return res


def reference(base, a, work, fmus) -> dict:
    scen = scenario(work / f"{base}_fmu.toml", base, a.stop, a.onset, None)
    proc, summary, d = formation_run(scen, work / "out", fmus, 1200)
    assert summary and summary["status"] == "ok", proc.stderr[-2000:]
    return {"summary": summary, "pose": columns(d, ["leader.plant.pose.x", "leader.plant.pose.y"])}


def loss(drive, a, work, fmus) -> dict:
    """SIGKILL the master mid-run; the bus recording says when each drive stopped applying torque."""
    import can

    from bridges.odrive.cansimple import HEARTBEAT, IDLE, SET_INPUT_TORQUE, CanSimple

    log = work / f"loss_{drive}.log"
    logger = subprocess.Popen([sys.executable, "-m", "can.logger", "-i", "udp_multicast", "-c", GROUP[drive], "-f",
                               str(log)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    sim = subprocess.Popen(sim_command(drive), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    scen = scenario(work / f"loss_{drive}.toml", "attack_free", 3600.0, None, remote_of(drive))
    try:
        started([sim], drive)
        master = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(scen), "--out",
                                   str(work / "out"), "--fmus", fmus], stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        time.sleep(a.loss_after)
        running = master.poll() is None  # still running when killed (not stopped by an error)
        master.kill()
        master.wait()
        time.sleep(1.5)
    finally:
        stop_all([sim, logger])
    frames = list(can.LogReader(str(log)))
    res = {"case": "loss", "drive": drive, "master_running_when_killed": running}
    if drive == "odrive":
        codec, out = CanSimple(), {}
        wd = codec.error_bit("WATCHDOG_TIMER_EXPIRED")
        last_cmd = max(m.timestamp for m in frames if not m.is_error_frame and m.arbitration_id & 0x1F ==
                       codec.cmd(SET_INPUT_TORQUE))
        for m in frames:
            if m.timestamp > last_cmd and not m.is_error_frame and m.arbitration_id & 0x1F == codec.cmd(HEARTBEAT):
                node, _, sig = codec.decode(m)
                if sig["Axis_State"] == IDLE and int(sig["Axis_Error"]) & wd and node not in out:
                    out[node] = round(m.timestamp - last_cmd, 4)
        limit = 0.2  # the transport's default watchdog_timeout
    else:
        out, limit = cia402_loss(frames)
    res |= {"zero_torque_after_s": out, "limit_s": limit,
            "ok": running and len(out) == 2 and all(v <= limit + 0.02 for v in out.values())}
    return res


def cia402_loss(frames):
    """CiA 402: the time from the master's last heartbeat to each drive's EMCY 8130h."""
    from bridges.cia402.objects import MASTER_HEARTBEAT_LOSS, MASTER_NODE

    hb = [m.timestamp for m in frames if m.arbitration_id == 0x700 + MASTER_NODE]
    out = {}
    for m in frames:
        if 0x81 <= m.arbitration_id <= 0xFF and len(m.data) == 8 and hb and m.timestamp > hb[-1]:
            code = int.from_bytes(m.data[:2], "little")
            if code == MASTER_HEARTBEAT_LOSS and m.arbitration_id - 0x80 not in out:
                out[m.arbitration_id - 0x80] = round(m.timestamp - hb[-1], 4)
    from bridges.cia402.drive import CiA402Options
    return out, CiA402Options().heartbeat_timeout


def fault(drive, kind, a, work, fmus) -> dict:
    at = 2.0
    flag = {"silent": "--silent-at", "bus-off": "--bus-off-at"}[kind]
    sim = subprocess.Popen(sim_command(drive, flag, str(at)), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True, cwd=ROOT)
    scen = scenario(work / f"fault_{drive}_{kind.replace('-', '')}.toml", "attack_free", 60.0, None, remote_of(drive))
    try:
        started([sim], drive)
        t0 = time.monotonic()
        proc, summary, d = formation_run(scen, work / "out", fmus, 600)
        wall = time.monotonic() - t0
    finally:
        stop_all([sim])
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip() and not ln.startswith("WARNING")]
    until = (summary or {}).get("simulated_until")
    rows = len(columns(d, ["time"])["time"]) if d.joinpath("results.csv").is_file() else 0
    want = "silent" if kind == "silent" else "bus-off"
    res = {"case": "fault", "drive": drive, "fault": kind, "exit": proc.returncode, "lines": lines[-2:],
           "simulated_until": until, "rows_kept": rows, "wall_s": round(wall, 2)}
    # stopped within two heartbeat periods (0.2 s) plus a step of the fault, results kept
    # the fault comes `at` s after closed loop, the run starts a little later (the FMUs' set-up)
    res["ok"] = (proc.returncode == 1 and len(lines) == 1 and want in lines[0].split(" failed at ")[-1]
                 and until is not None
                 and at - 1.0 <= until <= at + 0.5 and rows > 10)
    return res


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--stop", type=float, default=150.0)
    ap.add_argument("--onset", type=float, help="move the attacks' onset here (default: the scenario's, 90 s)")
    ap.add_argument("--only", default="fresh,loss,faults")
    ap.add_argument("--drives", default="odrive")
    ap.add_argument("--rates", default="10,2,rtr", help="ODrive encoder_msg_rate_ms values of the fresh runs "
                                                       "(rtr: estimates asked for at the read)")
    ap.add_argument("--phase-ms", type=float, help="ODrive estimates this long after the first torque command "
                                                   "(9: just after the master's read, the worst case)")
    ap.add_argument("--loss-after", type=float, default=4.0, help="wall seconds of run before the SIGKILL")
    ap.add_argument("--fmus")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if not a.inside:
        if not available():
            print("drives.py: udp_multicast between processes needs a network namespace: run as root with iproute2",
                  file=sys.stderr)
            return 2
        return in_namespace(__file__, argv)
    from orchestrator.run.runner import ensure_fmus

    fmus = str(ensure_fmus(a.fmus))
    drives, only = a.drives.split(","), a.only.split(",")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        if "fresh" in only:
            for base in ("paper1_case1", "paper2_covert1"):
                ref = reference(base, a, work, fmus)
                for drive in drives:
                    for rate in ([r if r == "rtr" else int(r) for r in a.rates.split(",")] if drive == "odrive"
                                 else [None]):
                        rows.append(fresh(drive, base, rate, a, work, fmus, ref))
                        print(json.dumps(rows[-1]), flush=True)
        for drive in drives:
            if "loss" in only:
                rows.append(loss(drive, a, work, fmus))
                print(json.dumps(rows[-1]), flush=True)
            if "faults" in only:
                for kind in ("silent", "bus-off"):
                    rows.append(fault(drive, kind, a, work, fmus))
                    print(json.dumps(rows[-1]), flush=True)
    ok = sum(r["ok"] for r in rows)
    print(json.dumps({"cases": len(rows), "ok": ok}))
    return 0 if ok == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
