"""Helpers shared by the test tiers."""

import json
import subprocess
import sys
import time

import numpy as np

from bridges.common import free_port  # noqa: F401  (re-exported for the tests)


def load_results(path):
    """(columns, {column: array}, data) of a results.csv."""
    cols = open(path).readline().strip().split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return cols, {c: data[:, i] for i, c in enumerate(cols)}, data


class Output:
    """The stdout of ``proc`` (piped, text), read by a thread as it comes (a full pipe never
    blocks the process): ``lines`` so far, ``wait_for`` an observable ready state, ``all``
    once the process has ended."""

    def __init__(self, proc):
        import threading

        self.proc, self.lines = proc, []
        self._cond = threading.Condition()
        self._done = False
        self._thread = threading.Thread(target=self._pump, daemon=True, name="output")
        self._thread.start()

    def _pump(self):
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
        with self._cond:
            self._done = True
            self._cond.notify_all()

    def wait_for(self, ready, limit: float, what: str) -> str:
        """The first line for which ``ready(line)`` holds, within ``limit`` s; else fails
        naming ``what`` with the output so far (also when the process ends first)."""
        deadline = time.monotonic() + limit
        seen = 0
        with self._cond:
            while True:
                for line in self.lines[seen:]:
                    if ready(line):
                        return line
                seen = len(self.lines)
                if self._done:
                    raise AssertionError(f"{what}: ended (exit {self.proc.wait()}) before it was ready; output: "
                                         f"{''.join(self.lines)[-3000:]}")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"{what}: not ready within {limit:g} s; output: "
                                         f"{''.join(self.lines)[-3000:]}")
                self._cond.wait(left)

    def all(self, timeout: float = 60.0) -> str:
        """Everything it printed, once it has ended."""
        self.proc.wait(timeout=timeout)
        self._thread.join(timeout=timeout)
        return "".join(self.lines)


def wait_line(proc, ready, limit: float, what: str) -> Output:
    """Start reading ``proc``'s stdout and wait for its ready line (see :class:`Output`)."""
    out = Output(proc)
    out.wait_for(ready, limit, what)
    return out


def start_server(args, timeout=120.0):
    """Start `formation serve ...` in a subprocess; return it once it printed 'ready'."""
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator.cli", "serve", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        wait_line(proc, lambda ln: ln.strip() == "ready", timeout, f"formation serve {' '.join(args[:3])}")
    except AssertionError:
        proc.kill()
        proc.wait()
        raise
    return proc


def stop_server(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def interrupt(proc, limit: float, what: str) -> str:
    """Ctrl-C to ``proc`` and its end within ``limit`` s (its output returned). One that does
    not end is made to print every thread's stack (SIGABRT: start it with ``-X faulthandler``)
    and the test fails with that: a hang is shown where it is, not as a timeout."""
    import signal

    proc.send_signal(signal.SIGINT)
    try:
        out, err = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
        raise AssertionError(f"{what} did not end within {limit:g} s of Ctrl-C; its stacks: "
                             f"{((out or '') + (err or ''))[-6000:]}") from None
    return (out or "") + (err or "")


def settled(path, quiet: float = 2.0, limit: float = 60.0) -> None:
    """Wait until the file ``path`` (written by another process as frames arrive) has not grown
    for ``quiet`` seconds; fails after ``limit`` seconds naming it."""
    t0 = last_change = time.monotonic()
    size = -1
    while True:
        now_size = path.stat().st_size if path.exists() else -1
        now = time.monotonic()
        if now_size != size:
            size, last_change = now_size, now
        elif now - last_change >= quiet:
            return
        assert now - t0 < limit, f"{path} still growing after {limit:g} s"
        time.sleep(0.1)


def last_time(folder, pattern: str) -> float:
    """The time column of the last complete row of the results file matching ``pattern`` under
    ``folder`` (a run in progress writes it as it goes); -inf while there is none."""
    for path in sorted(folder.glob(pattern)) if folder.is_dir() else []:
        try:
            rows = path.read_text().splitlines()
        except OSError:
            continue
        for line in reversed(rows[1:-1]):  # the last line may be half written
            try:
                return float(line.split(",", 1)[0])
            except ValueError:
                continue
    return float("-inf")


def valgrind_errors(stderr: str) -> list[str]:
    """The reports of invalid accesses (read, write, free) in valgrind's output, one text each."""
    blocks, cur = [], []
    for ln in stderr.splitlines():
        body = ln.split("== ", 1)[-1] if ln.startswith("==") else None
        if body is None or not body.strip():
            if cur:
                blocks.append("\n".join(cur))
            cur = []
            continue
        if cur or any(k in body for k in ("Invalid read", "Invalid write", "Invalid free", "Mismatched free")):
            cur.append(body)
    if cur:
        blocks.append("\n".join(cur))
    return blocks



class HandMaster:
    """The master's end of a Zenoh lockstep session written out by hand: a SETUP with a key
    exchange offer (:mod:`bridges.auth`), then requests under the session key."""

    def __init__(self, session: int, psk: bytes | None = None):
        from bridges.auth import Exchange, setup_key

        self.session, self.exchange, self.setup_key = session, Exchange(psk), setup_key(psk)
        self.send = self.recv = None

    def setup(self, seq: int, request: dict) -> bytes:
        from bridges.zenoh import SETUP, encode

        return encode(SETUP, 0, seq, 0, 0.0, 0.0, [], json.dumps({**request, "auth": self.exchange.offer()}),
                      session=self.session, key=self.setup_key)

    def accepted(self, reply: bytes):
        """The setup reply, its tag checked under the derived key (kept for the requests after)."""
        from bridges.zenoh import decode

        m = decode(reply)
        if m.status == 0:
            self.send, self.recv = self.exchange.keys(json.loads(m.text)["auth"], self.session, master=True)
            decode(reply, key=self.recv)
        return m

    def request(self, kind: int, seq: int, values=(), text: str = "", t: float = 0.0, dt: float = 0.01) -> bytes:
        from bridges.zenoh import DESCRIBE, encode

        key = self.setup_key if kind == DESCRIBE or self.send is None else self.send
        return encode(kind, 0, seq, 0, t, dt, list(values), text, session=self.session, key=key)
