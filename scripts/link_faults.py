"""Network faults on the TCP link between `formation run` and `formation serve --zenoh`,
injected by a proxy of this script on loopback (the master connects to the proxy, the proxy to
the server). Every run must end either bit-identical to the local run (`cmp` of results.csv)
or with one line naming the link and the check that failed, and never with a value on disk
that differs from the local run's at that time. Prints a Markdown table with the counters of
bad checksums and retries of both sides; exits 1 if a run broke the rule.

    python scripts/link_faults.py [--fmus DIR] [--tries 10] [--stop 20] [--quick]

Faults: none, latency, writes cut to 1 byte, a short stall (below the timeout), a long stall
(30 s, above it), one reset, a reset every 2 s during a 60 s run, the server killed, the proxy
gone, a rival master on the key, and one byte in 1,000 / 20,000 / 100,000 flipped, in each
direction, `--tries` runs each. `--quick` is the CI version (tests/robust/test_link_faults.py).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCENARIO = """name = "{name}"
[run]
step = 0.01
stop = {stop}
[[attack]]
robot = "leader"
type = "covert"
onset = 5.0
duration = 2.0
offset = [0.5, 1.0]
sensor_onset = 5.0
[remote."leader.ctrl"]
transport = "zenoh"
connect = ["tcp/127.0.0.1:{port}"]
timeout = {timeout}
retry = 0.2
"""
TIMEOUT = 5.0
AT = 3.0  # [s] after the master's start: when a one-off fault strikes


class Proxy:
    """A TCP proxy on loopback with faults: byte flips per direction, stalls, resets, delay,
    writes cut short; ``up`` is master -> server, ``down`` server -> master."""

    def __init__(self, target_port: int, seed: int = 0):
        self.target = target_port
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.flip = {"up": 0.0, "down": 0.0}
        self.stall_until = 0.0
        self.delay = 0.0
        self.chunk = 0
        self.flipped = {"up": 0, "down": 0}
        self.rng = random.Random(seed)
        self.conns: list = []
        self.lock = threading.Lock()
        self.open = True
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self):
        while self.open:
            try:
                a, _ = self.sock.accept()
            except OSError:
                return
            try:
                b = socket.create_connection(("127.0.0.1", self.target))
            except OSError:
                a.close()
                continue
            for s in (a, b):
                s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            with self.lock:
                self.conns.append((a, b))
            threading.Thread(target=self._pump, args=(a, b, "up"), daemon=True).start()
            threading.Thread(target=self._pump, args=(b, a, "down"), daemon=True).start()

    def _pump(self, src, dst, way):
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                while time.monotonic() < self.stall_until:
                    time.sleep(0.01)
                if self.delay:
                    time.sleep(self.delay)
                p = self.flip[way]
                if p:
                    buf = bytearray(data)
                    n = _binomial(self.rng, len(buf), p)
                    for i in self.rng.sample(range(len(buf)), n):
                        buf[i] ^= 1 << self.rng.randrange(8)
                    self.flipped[way] += n
                    data = bytes(buf)
                if self.chunk:
                    for i in range(0, len(data), self.chunk):
                        dst.sendall(data[i:i + self.chunk])
                else:
                    dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                try:
                    s.close()
                except OSError:
                    pass

    def reset(self):
        """RST every open connection (SO_LINGER 0); Zenoh reconnects through the proxy."""
        with self.lock:
            conns, self.conns = self.conns, []
        for pair in conns:
            for s in pair:
                try:
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
                    s.close()
                except OSError:
                    pass

    def close(self):
        self.open = False
        self.sock.close()
        self.reset()


def _binomial(rng, n, p) -> int:
    """Flips in ``n`` bytes with probability ``p`` each (Poisson for small p)."""
    lam, k, t = n * p, 0, rng.expovariate(1.0)
    while t < lam:
        k += 1
        t += rng.expovariate(1.0)
    return min(k, n)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_server(fmus: Path, port: int):
    p = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "serve", "--zenoh", "--listen",
                          f"tcp/127.0.0.1:{port}", "--system", "links", "--lease", "2", "--fmus", str(fmus),
                          "leader.ctrl=LeaderController"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         cwd=ROOT)
    while True:
        line = p.stdout.readline()
        if not line:
            raise RuntimeError(f"formation serve did not start: {p.stderr.read()[-2000:]}")
        if line.strip() == "ready":
            return p


def stop_server(p) -> dict:
    """Stop the server; its counters (the `served <name>: {...}` line at exit)."""
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
    try:
        _, err = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        _, err = p.communicate()
    for line in err.splitlines():
        if line.startswith("served leader.ctrl: "):
            return json.loads(line.split(": ", 1)[1])
    return {}


def rows(path: Path) -> list:
    try:
        return path.read_text().splitlines()
    except OSError:
        return []


def run_master(work: Path, fmus: Path, name: str, port: int, stop: float, action=None):
    toml = work / f"{name}.toml"
    toml.write_text(SCENARIO.format(name=name, stop=stop, port=port, timeout=TIMEOUT))
    out = work / "out"
    p = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "run", str(toml), "--out", str(out), "--fmus",
                          str(fmus), "-q"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    if action is not None:
        threading.Thread(target=action, daemon=True).start()
    t0 = time.monotonic()
    try:
        so, se = p.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        p.kill()
        so, se = p.communicate()
    return p.returncode, (so + se), out / name, time.monotonic() - t0


def local_run(work: Path, fmus: Path, stop: float) -> list:
    work.mkdir(parents=True, exist_ok=True)
    toml = work / "local.toml"
    text = SCENARIO.format(name="local", stop=stop, port=1, timeout=TIMEOUT)
    toml.write_text(text.split('[remote."leader.ctrl"]')[0])
    subprocess.run([sys.executable, "-m", "orchestrator.cli", "run", str(toml), "--out", str(work / "out"), "--fmus",
                    str(fmus), "-q"], check=True, cwd=ROOT, capture_output=True)
    return rows(work / "out" / "local" / "results.csv")


def judge(code, text, got, local) -> tuple[str, bool]:
    """(outcome, ok): identical, or one line and every row on disk equal to the local run's."""
    lines = [ln for ln in text.strip().splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("formation:") or ": FAILED: " in ln]
    tb = "Traceback" in text
    if code == 0 and got == local:
        return "identical", not tb
    prefix = got[:1] == local[:1] and all(a == b for a, b in zip(got[1:], local[1:]))
    if code == 0:
        return "ok, but differs", False
    one_line = len(errors) == 1 and not tb and "leader.ctrl" in errors[0]
    why = errors[0].split("FAILED: ", 1)[-1] if errors else " / ".join(lines[-2:])
    return (f"stopped at row {max(len(got) - 1, 0)} (exit {code}): {why[:160]}",
            one_line and prefix and len(got) <= len(local))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fmus")
    ap.add_argument("--tries", type=int, default=10)
    ap.add_argument("--stop", type=float, default=20.0)
    ap.add_argument("--quick", action="store_true", help="one try of a few faults (CI)")
    args = ap.parse_args(argv)
    if args.fmus:
        fmus = Path(args.fmus)
    else:
        from orchestrator.run.runner import ensure_fmus

        fmus = ensure_fmus()
    work = Path(tempfile.mkdtemp(prefix="link_faults_"))
    stop, tries = (10.0, 1) if args.quick else (args.stop, args.tries)
    local = {s: local_run(work / f"l{s}", fmus, s) for s in sorted({stop, 60.0 if not args.quick else stop})}
    faults = _faults(args.quick, tries)
    table, bad = [], 0
    for name, n, run_stop, setup in faults:
        for i in range(n):
            srv_port = free_port()
            server = start_server(fmus, srv_port)
            proxy = Proxy(srv_port, seed=1000 * i + len(table))
            d = work / f"{name.replace(' ', '_').replace('/', '_')}-{i}"
            d.mkdir(parents=True)
            action = setup(proxy, server, fmus, d)
            code, text, res, wall = run_master(d, fmus, "links", proxy.port, run_stop or stop, action)
            proxy.close()
            counts = stop_server(server)
            got = rows(res / "results.csv")
            outcome, ok = judge(code, text, got, local[run_stop or stop])
            master = _master_counts(res)
            bad += not ok
            if not ok:
                print(f"  exit {code}; output: {text.strip()[-1500:]}", file=sys.stderr)
            table.append(f"| {name} | {i + 1} | {'yes' if ok else '**NO**'} | {outcome} | {wall:.1f} | "
                         f"{proxy.flipped['up']}/{proxy.flipped['down']} | {master.get('corrupt', '-')} | "
                         f"{counts.get('corrupt', '-')} | {master.get('retried', '-')} | "
                         f"{counts.get('duplicate', '-')} |")
            print(table[-1], file=sys.stderr, flush=True)
    print("| fault | try | rule kept | outcome | wall [s] | bytes flipped up/down | corrupt (master) | "
          "corrupt (server) | retried (master) | repeats answered from cache (server) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(table))
    print(f"\n{len(table)} runs, {bad} broke the rule")
    shutil.rmtree(work, ignore_errors=True)
    return 1 if bad else 0


def _master_counts(res: Path) -> dict:
    try:
        meta = json.loads((res / "metadata.json").read_text())
        return meta["stats"]["remote"]["leader.ctrl"]
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def _at(delay, fn):
    def action():
        time.sleep(delay)
        fn()
    return action


def _faults(quick: bool, tries: int) -> list:
    """(name, runs, stop or None, setup(proxy, server, fmus, folder) -> action or None)."""

    def none(px, srv, fmus, d):
        return None

    def latency(px, srv, fmus, d):
        px.delay = 0.002

    def trickle(px, srv, fmus, d):
        px.chunk = 1

    def stall(seconds):
        return lambda px, srv, fmus, d: _at(AT, lambda: setattr(px, "stall_until", time.monotonic() + seconds))

    def reset_once(px, srv, fmus, d):
        return _at(AT, px.reset)

    def reset_every_2s(px, srv, fmus, d):
        def action():
            while px.open:
                time.sleep(2.0)
                px.reset()
        return action

    def kill_server(px, srv, fmus, d):
        return _at(AT, lambda: srv.send_signal(signal.SIGKILL))

    def proxy_gone(px, srv, fmus, d):
        return _at(AT, px.close)

    def rival(px, srv, fmus, d):
        def action():  # another master sets the same component up mid-run: refused, the run goes on
            time.sleep(AT)
            (d / "rival").mkdir()
            code, text, _, _ = run_master(d / "rival", fmus, "links", px.port, 1.0)
            print(f"  rival master: exit {code}: {text.strip().splitlines()[-1][:150] if text.strip() else ''}",
                  file=sys.stderr, flush=True)
        return action

    def flips(p, way):
        def setup(px, srv, fmus, d):
            px.flip[way] = p
        return setup

    if quick:
        return [("none", 1, None, none), ("reset once", 1, None, reset_once),
                ("1 byte in 1,000 flipped, up", 1, None, flips(1e-3, "up")),
                ("1 byte in 20,000 flipped, down", 1, None, flips(5e-5, "down"))]
    out = [("none", 1, None, none), ("latency 2 ms per chunk", 1, None, latency),
           ("writes of 1 byte", 1, None, trickle), ("stall 1 s", 1, None, stall(1.0)),
           ("stall 30 s", 1, None, stall(30.0)), ("reset once", 1, None, reset_once),
           ("reset every 2 s, 60 s run", 1, 60.0, reset_every_2s), ("server killed", 1, None, kill_server),
           ("proxy gone", 1, None, proxy_gone), ("rival master", 1, None, rival)]
    for p, label in ((1e-3, "1,000"), (5e-5, "20,000"), (1e-5, "100,000")):
        for way in ("up", "down"):
            out.append((f"1 byte in {label} flipped, {way}", tries, None, flips(p, way)))
    return out


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
