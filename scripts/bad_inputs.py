"""Every bad input of the reliability issue through the real CLI: prints a Markdown table of
what happened (tracebacks, crashes, silently accepted, earlier results lost) and exits 1 if
any of the last four columns is not 0.

    python scripts/bad_inputs.py [--fmus DIR]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.robust.bad_inputs import (  # noqa: E402
    BAD_CAMPAIGNS,
    BAD_PATHS,
    BAD_SCENARIOS,
    DIVERGING_CHAIN,
    OUTSIDE,
    bad_path_files,
    broken_library,
    fmu_folder_with,
    no_binaries,
    ssp_file,
)

SSD_NS = 'xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"'


def formation(*args):
    return subprocess.run([sys.executable, "-m", "orchestrator.cli", *args], capture_output=True, text=True,
                          timeout=300)


def file_cases(work: Path, fmus: Path) -> dict:
    """name -> (CLI arguments); each must be refused with one line."""
    (work / "binary.toml").write_bytes(bytes(range(256)) * 4)
    (work / "not_zip.ssp").write_bytes(b"not a zip")
    (work / "empty_system.ssd").write_text(f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="s">'
                                           '<ssd:System name="s"/></ssd:SystemStructureDescription>')
    with zipfile.ZipFile(fmus / "RobotPlant.fmu") as z:
        md = z.read("modelDescription.xml")
    comp = ('<ssd:Elements><ssd:Component name="p" source="resources/RobotPlant.fmu"/></ssd:Elements>')
    (work / "bad_stop.ssd").write_text(f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="s">'
                                       f'<ssd:System name="s">{comp}</ssd:System><ssd:DefaultExperiment '
                                       'stopTime="soon"/></ssd:SystemStructureDescription>')
    bomb = work / "bomb.ssp"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", "<x/>")
        with z.open("resources/big.bin", "w", force_zip64=True) as f:
            for _ in range(2048):
                f.write(bytes(1 << 20))
    for name, mutate in (("nobin", lambda n, d: None if n.startswith("binaries/linux64") else d),
                         ("broken_so", lambda n, d: b"\x7fELF garbage" if n.endswith(".so") else d)):
        fmu = work / name / "resources" / "RobotPlant.fmu"
        fmu.parent.mkdir(parents=True)
        with zipfile.ZipFile(fmus / "RobotPlant.fmu") as zin, zipfile.ZipFile(fmu, "w") as zout:
            for item in zin.infolist():
                data = mutate(item.filename, zin.read(item.filename))
                if data is not None:
                    zout.writestr(item, data)
        (work / name / "SystemStructure.ssd").write_text(
            f'<ssd:SystemStructureDescription {SSD_NS} version="1.0" name="s"><ssd:System name="s">{comp}'
            '</ssd:System></ssd:SystemStructureDescription>')
        (work / f"{name}.toml").write_text(f'name = "{name}"\nsystem = "{name}/SystemStructure.ssd"\n[run]\n'
                                           'stop = 0.1\n')
    assert md
    elsewhere = work / "elsewhere"
    elsewhere.mkdir()
    shutil.copy(fmus / "ReferenceCart.fmu", elsewhere)
    ssp_file(work / "outside.ssp", fmus, {"cart": "ReferenceCart"},
             sources={"cart": OUTSIDE + str(elsewhere / "ReferenceCart.fmu").lstrip("/")})
    ssp_file(work / "passwd.ssp", fmus, {"cart": "ReferenceCart"}, sources={"cart": OUTSIDE + "etc/passwd"})
    ssp_file(work / "dangling.ssp", fmus, {"cart": "ReferenceCart", "ctrl": "LeaderController"},
             connections=[(("cart", "pose.x"), ("ctrl", "y.nonexistent"))])
    fmu_folder_with(fmus, work / "fmus_nobin", "RobotPlant", no_binaries)
    fmu_folder_with(fmus, work / "fmus_broken", "RobotPlant", broken_library)
    (work / "notes.txt").write_text("hello")
    (work / "garbage.dbc").write_text("hello\n")
    (work / "chain10.toml").write_text(DIVERGING_CHAIN[0])
    return {
        "binary file as scenario": ["validate", str(work / "binary.toml")],
        "run x.ssp (not a scenario)": ["run", str(work / "not_zip.ssp"), "--out", str(work / "o")],
        "empty <System/>": ["validate", str(work / "empty_system.ssd")],
        "DefaultExperiment stopTime=soon": ["validate", str(work / "bad_stop.ssd")],
        "2 GiB zip bomb in an .ssp": ["validate", str(bomb)],
        "FMU without binaries": ["run", str(work / "nobin.toml"), "--out", str(work / "o")],
        "FMU with a broken .so": ["run", str(work / "broken_so.toml"), "--out", str(work / "o")],
        "dbc --base-id zz": ["dbc", "paper2_covert2", "f1.ctrl", "--out", str(work / "x.dbc"), "--base-id", "zz"],
        "serve --listen garbage": ["serve", "--zenoh", "--listen", "garbage", "leader.ctrl=LeaderController"],
        "serve --rate -1": ["serve", "--zenoh", "--rate", "-1", "leader.ctrl=LeaderController"],
        # round 3: what an SSP may read, files named as the user gave them
        "SSP source outside the package": ["run", str(work / "outside.ssp"), "--out", str(work / "o")],
        "SSP source ../../etc/passwd": ["validate", str(work / "passwd.ssp")],
        "SSP connection to a missing input": ["validate", str(work / "dangling.ssp")],
        "--fmus with an FMU without binaries": ["run", "attack_free", "--stop", "0.1", "--fmus",
                                                str(work / "fmus_nobin"), "--out", str(work / "o")],
        "--fmus with a broken .so": ["run", "attack_free", "--stop", "0.1", "--fmus", str(work / "fmus_broken"),
                                     "--out", str(work / "o")],
        "serve --can --dbc notes.txt": ["serve", "--can", "--interface", "virtual", "--channel", "b", "--dbc",
                                        str(work / "notes.txt"), "leader.ctrl=LeaderController"],
        "serve --can --dbc garbage.dbc": ["serve", "--can", "--interface", "virtual", "--channel", "b", "--dbc",
                                          str(work / "garbage.dbc"), "leader.ctrl=LeaderController"],
    }


# the file (or component) each case's one line must name: never a temporary or staging folder
NAMES = {"SSP source outside the package": "outside.ssp!SystemStructure.ssd: component 'cart'",
         "SSP source ../../etc/passwd": "passwd.ssp!SystemStructure.ssd: component 'cart'",
         "SSP connection to a missing input": "dangling.ssp!SystemStructure.ssd",
         "--fmus with an FMU without binaries": "fmus_nobin/RobotPlant.fmu",
         "--fmus with a broken .so": "fmus_broken/RobotPlant.fmu",
         "serve --can --dbc notes.txt": "notes.txt", "serve --can --dbc garbage.dbc": "garbage.dbc",
         "FMU without binaries": "RobotPlant.fmu", "FMU with a broken .so": "RobotPlant.fmu"}


def run_cases(work: Path, fmus: Path) -> list:
    """Runs that fail on purpose: (case, exit, the line, right, traceback, silently wrong, data lost)."""
    out = []
    chain = formation("run", str(work / "chain10.toml"), "--set", DIVERGING_CHAIN[1], "--fmus", str(fmus), "--out",
                      str(work / "runs"))
    line = next((ln for ln in chain.stdout.splitlines() if "FAILED" in ln), chain.stderr.strip()[-200:])
    right = chain.returncode == 1 and "component 'f9.ctrl'" in line
    out.append(("diverging 10-robot chain (f9.ctrl's gain k4 = 1e200)", chain, line, right, 0, int(not right), 0))
    if os.geteuid() == 0:
        for size, case in (("300k", "disk full while drawing the figures"), ("150k", "disk full on the second run")):
            mnt = work / f"disk{size}"
            mnt.mkdir()
            subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)], check=True)
            try:
                args = ["run", "attack_free", "--stop", "3", "--fmus", str(fmus), "--out", str(mnt / "o")]
                first = formation(*args)
                kept = (mnt / "o" / "attack_free" / "results.csv").read_bytes() if first.returncode else b""
                p = formation(*args) if size == "150k" else first
                said = p.stdout + p.stderr
                line = next((ln for ln in said.splitlines() if "attack_free" in ln and "report" not in ln), said[-200:])
                folder = mnt / "o" / "attack_free"
                summary = folder / "summary.json"
                says_ok = summary.exists() and '"status": "ok"' in summary.read_text()
                lost = int(size == "150k" and (folder / "results.csv").read_bytes() != kept)
                right = (p.returncode != 0 and str(folder) in line and ".partial" not in said and not says_ok)
                out.append((case, p, line, right, int("Traceback" in said), int(says_ok), lost))
            finally:
                subprocess.run(["umount", "-l", str(mnt)], check=False)
    return out


def path_cases(work: Path, fmus: Path) -> dict:
    """Issue 42: an SSP (and a campaign on it) whose remote names a file out of bounds (written out
    of the run's output folder, read out of the SSP's): name -> (CLI arguments, what the line names).
    The victim, ``work/victim.txt``, must stay as it was (counted as data lost)."""
    ssps = bad_path_files(work, fmus)
    out = {}
    for case, ssp in ssps.items():
        where = f"{ssp.name}!SystemStructure.ssd: component 'cart' {BAD_PATHS[case][1]}"
        out[f"validate SSP {case}"] = (["validate", str(ssp)], where)
        out[f"run SSP {case}"] = (["run", str(ssp), "--out", str(work / "elsewhere" / "out")], where)
    camp = work / "paths_campaign.toml"
    first = next(iter(ssps))
    camp.write_text(f'[campaign]\nscenario = "{ssps[first]}"\n')
    out[f"campaign on the SSP {first}"] = (["campaign", str(camp), "--out", str(work / "c")],
                                           f"{ssps[first].name}!SystemStructure.ssd: component 'cart'")
    return out


def link_cases(work: Path) -> dict:
    """Issue 42: servers and gateways that would let anyone in, key files that are not keys or that
    others may read: name -> (CLI arguments, what the line says)."""
    from bridges.common import free_port

    keys = {"short": ("ab" * 8, 0o600), "not hex": ("zz" * 16, 0o600), "readable by others": ("ab" * 16, 0o644)}
    for name, (text, mode) in keys.items():
        f = work / f"{name.replace(' ', '_')}.key"
        f.write_text(text)
        f.chmod(mode)
    gw = ["can-gateway", "--interface", "virtual", "--channel", "bad_inputs", "--key", "rig/can0"]
    out = {"serve beyond loopback without a key file": (["serve", "--zenoh", "--listen", f"tcp/0.0.0.0:{free_port()}",
                                                         "leader.ctrl=LeaderController"], "without a key file"),
           "serve connecting beyond loopback without a key file": (
               ["serve", "--zenoh", "--connect", "tcp/192.0.2.1:7447", "leader.ctrl=LeaderController"],
               "without a key file"),
           "can-gateway beyond loopback without a key file": (gw + ["--listen", f"tcp/0.0.0.0:{free_port()}"],
                                                              "without a key file"),
           "keygen over an existing file": (["keygen", str(work / "short.key")], "File exists")}
    for name, (_, _) in keys.items():
        f = str(work / f"{name.replace(' ', '_')}.key")
        out[f"serve --key-file {name}"] = (["serve", "--zenoh", "--key-file", f, "leader.ctrl=LeaderController"],
                                           f"key file {f}")
        out[f"can-gateway --key-file {name}"] = (gw + ["--key-file", f], f"key file {f}")
    return out


# issue 42, four ways to lose rows or block: each one line, nothing already computed lost
def campaign_number_cases(work: Path) -> dict:
    """A campaign file with a string for a number: name -> (CLI arguments, what the line names)."""
    out = {}
    for name, (text, needle) in sorted(BAD_CAMPAIGNS.items()):
        f = work / f"{name}.toml"
        f.write_text(text)
        out[f"campaign {name}"] = (["campaign", str(f), "--out", str(work / "c_numbers")], needle)
    return out


def lose_or_block_cases(work: Path, fmus: Path) -> list:
    """Rows as :func:`run_cases`: MCAP on a disk that fills (root: a tmpfs), --live with clients
    that never finish the WebSocket handshake, Ctrl-C to a campaign's process group."""
    return [*_mcap_disk_fills(work, fmus), _live_stuck_clients(work, fmus), _campaign_ctrl_c(work, fmus)]


def _mcap_disk_fills(work: Path, fmus: Path) -> list:
    if os.geteuid() != 0:
        return []
    ref = formation("run", "attack_free", "--stop", "5", "--no-figures", "--fmus", str(fmus), "--out",
                    str(work / "ref"))
    mnt = work / "disk_mcap"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=6m", "tmpfs", str(mnt)], check=True)
    try:  # 200 KiB left: the journal (150 KB) fits, results.mcap then does not
        free = os.statvfs(mnt).f_bavail * os.statvfs(mnt).f_frsize
        (mnt / "filler").write_bytes(bytes(max(0, free - (200 << 10))))
        p = formation("run", "attack_free", "--stop", "5", "--format", "mcap", "--fmus", str(fmus), "--out",
                      str(mnt / "o"))
        said, d = p.stdout + p.stderr, mnt / "o" / "attack_free"
        line = next((ln for ln in said.splitlines() if ln.startswith("attack_free:")), said[-200:])
        kept = (d / "results.csv").is_file() and ref.returncode == 0 and (d / "results.csv").read_bytes() == (
            work / "ref" / "attack_free" / "results.csv").read_bytes()
        says_ok = (d / "summary.json").is_file() and '"status": "ok"' in (d / "summary.json").read_text()
        right = (p.returncode == 1 and "results.mcap cannot be written (No space left on device)" in line
                 and len(p.stderr.strip().splitlines()) <= 1 and ".partial" not in said)
        return [("--format mcap, disk fills while results.mcap is written", p, line, right, int("Traceback" in said),
                 int(says_ok), int(not kept))]
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _live_stuck_clients(work: Path, fmus: Path) -> tuple:
    import socket
    import time
    from types import SimpleNamespace

    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", "attack_free", "--stop", "1",
                             "--realtime", "2", "--no-figures", "--fmus", str(fmus), "--out", str(work / "live"),
                             "--live", "127.0.0.1:0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    clients, after = [], float("inf")
    try:  # one client sends nothing, one half a WebSocket upgrade; both keep their sockets open
        port = int(proc.stdout.readline().split()[1].rsplit(":", 1)[1])
        clients = [socket.create_connection(("127.0.0.1", port), timeout=5) for _ in range(2)]
        clients[1].sendall(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\n")
        ran = proc.stdout.readline()
        t0 = time.monotonic()
        proc.wait(timeout=120)
        after = time.monotonic() - t0
    except (subprocess.TimeoutExpired, OSError, ValueError, IndexError):
        proc.kill()
        ran = ""
    finally:
        for c in clients:
            c.close()
    err = proc.stderr.read()
    lines = err.strip().splitlines()
    right = proc.returncode == 0 and ran.startswith("attack_free: ok") and after < 2.5 and len(lines) == 1
    line = f"exits {after:.1f} s after its run; {lines[-1] if lines else ''}"
    lost = not (work / "live" / "attack_free" / "results.csv").is_file()
    return ("--live, two clients that never finish the WebSocket handshake", SimpleNamespace(
        returncode=proc.returncode), line, right, int("Traceback" in err), 0, int(lost))


def _campaign_ctrl_c(work: Path, fmus: Path) -> tuple:
    import re
    import signal
    import time
    import tomllib
    from types import SimpleNamespace

    noise = tomllib.loads((ROOT / "orchestrator" / "campaigns" / "detectors.toml").read_text())["campaign"]["noise"]
    f = work / "ctrl_c.toml"
    f.write_text('[campaign]\nname = "small"\nscenario = "attack_free"\nstop = 14.0\n[campaign.noise]\n'
                 + "".join(f"{k} = {v}\n" for k, v in noise.items()) + '[sweep]\nattack = ["none", "fdi", "covert"]\n'
                 'onset = [12.5]\nnoise = [0.0, 1.0]\nseed = {range = [0, 6]}\n[calibration]\nruns = 2\n')
    out, whole = work / "ctrl_c", work / "ctrl_c_whole"
    cmd = [sys.executable, "-m", "orchestrator.cli", "campaign", str(f), "--fmus", str(fmus), "--no-report", "--out"]
    p = subprocess.Popen([*cmd, str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)  # as from a terminal: SIGINT to the group, the workers too
    deadline = time.monotonic() + 300
    while len(list((out / "table").glob("*.parquet"))) < 3 and time.monotonic() < deadline and p.poll() is None:
        time.sleep(0.05)
    os.killpg(p.pid, signal.SIGINT)
    _, err = p.communicate(timeout=300)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    again = subprocess.run([*cmd, str(out), "-q"], capture_output=True, text=True, timeout=600)
    subprocess.run([*cmd, str(whole), "-q"], capture_output=True, text=True, timeout=600)
    from orchestrator.campaign.execute import read_table

    same = again.returncode == 0 and read_table(out).equals(read_table(whole))
    right = p.returncode == 130 and bool(lines) and lines[-1] == "formation: stopped by Ctrl-C (SIGINT)" and \
        "Error" not in err
    kept = next((m.group(0) for m in [re.search(r"\d+ of \d+ runs", "\n".join(lines))] if m), "?")
    line = (f"{lines[-1] if lines else err[-100:]}; {kept} kept; the rerun's table is "
            + ("the whole campaign's" if same else "NOT the whole campaign's"))
    return ("Ctrl-C to a campaign's process group, then the same command", SimpleNamespace(returncode=p.returncode),
            line, right, int("Traceback" in err or "Traceback" in again.stderr), 0, int(not same))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fmus")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="formation_bad_"))
    if args.fmus:
        fmus = Path(args.fmus)
    else:
        from orchestrator.run.runner import ensure_fmus

        fmus = ensure_fmus()
    fmu_args = ["--fmus", str(fmus)]
    cases = {}
    for name, (text, needle) in sorted(BAD_SCENARIOS.items()):
        f = work / f"{name}.toml"
        f.write_text(text)
        line = text.strip().splitlines()[-1][:40].replace("|", "/")
        cases[f"validate {name} (`{line}`)"] = (["validate", *fmu_args, str(f)], needle, f)
        cases[f"run {name}"] = (["run", str(f), "--out", str(work / "out"), *fmu_args], needle, f)
    for name, (cli, needle) in path_cases(work, fmus).items():  # issue 42: paths in the user's files
        cases[name] = (cli, needle, None)
    for name, (cli, needle) in campaign_number_cases(work).items():  # issue 42: strings for numbers
        cases[name] = (cli, needle, None)
    for name, (cli, needle) in link_cases(work).items():  # issue 42: who may join a link
        cases[name] = (cli, needle, None)
    for name, cli in file_cases(work, fmus).items():
        cases[name] = (cli + (fmu_args if cli[0] in ("dbc", "serve") or cli[0] == "validate" and "--fmus" not in cli
                              else []), NAMES.get(name, ""), None)
    # earlier results that a refused run must leave alone
    sentinel = work / "out" / "sentinel.txt"
    sentinel.parent.mkdir(parents=True, exist_ok=True)
    sentinel.write_text("earlier results\n")
    rows, totals = [], [0, 0, 0, 0]
    for name, (cli, needle, _) in cases.items():
        p = formation(*cli)
        err = [ln for ln in p.stderr.strip().splitlines() if ln]
        tb = int("Traceback" in p.stderr or "Traceback" in p.stdout)
        crash = int(p.returncode < 0 or p.returncode in (134, 139))
        silent = int(p.returncode == 0)
        lost = int(not sentinel.is_file() or sentinel.read_text() != "earlier results\n"
                   or (work / "victim.txt").read_text() != "mine\n")
        one_line = (p.returncode == 2 and len(err) == 1 and needle in err[0] and "formation_fmu_" not in err[0]
                    and ".partial-" not in err[0])
        totals = [a + b for a, b in zip(totals, (tb, crash, silent, lost))]
        rows.append(f"| {name} | {p.returncode} | {'yes' if one_line else 'NO'} | {tb} | {crash} | {silent} | {lost} |")
    print("| bad input | exit | one line | tracebacks | crashes | silently accepted | data lost |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(rows))
    print(f"| **{len(cases)} inputs** | | | {totals[0]} | {totals[1]} | {totals[2]} | {totals[3]} |")
    runs = run_cases(work, fmus) + lose_or_block_cases(work, fmus)
    print("\n| run that fails | exit | what it says | right | tracebacks | silently wrong | data lost |")
    print("|---|---|---|---|---|---|---|")
    for case, p, line, right, tb, wrong, lost in runs:
        print(f"| {case} | {p.returncode} | `{line[:150].replace('|', '/')}` | {'yes' if right else 'NO'} | {tb} | "
              f"{wrong} | {lost} |")
        totals = [totals[0] + tb, totals[1], totals[2] + wrong, totals[3] + lost]
    shutil.rmtree(work, ignore_errors=True)
    bad_lines = sum("| NO |" in r for r in rows) + sum(not r[3] for r in runs)
    return 1 if any(totals) or bad_lines else 0


if __name__ == "__main__":
    sys.exit(main())
