"""``formation run --live``: the running co-simulation served through the Foxglove SDK's
WebSocket server, so Foxglove (``open connection`` -> ``ws://HOST:PORT``) shows the
formation's poses, every component's signals and the alarms as they happen. The channels are
those of :mod:`.topics`; a message is sent at every recording instant, stamped with the
simulated time, and the server's time is the simulated time."""

from __future__ import annotations

import logging
import threading
import time

from cosim_core.errors import ScenarioError
from cosim_core.observers import Observer
from orchestrator.run.topics import TOPIC_ALARMS, AlarmEdges, Layout, log_time

logger = logging.getLogger(__name__)
DEFAULT = "127.0.0.1:8765"
SETTLE = 0.25  # s without a new subscription: the client has subscribed to what it shows
STOP_GRACE = 0.5  # [s] the server has to stop before the connections it still holds are cut
NEEDS = "--live needs the Foxglove SDK: pip install 'formation-cosim[foxglove]'"


def parse_address(text: str) -> tuple[str, int]:
    """``HOST:PORT``, ``PORT`` or ``:PORT`` (host 127.0.0.1: give ``0.0.0.0`` to serve beyond
    this machine)."""
    host, _, port = text.rpartition(":")
    try:
        p = int(port)
    except ValueError:
        p = -1
    if not 0 <= p <= 65535:
        raise ScenarioError(f"--live {text}: expected HOST:PORT or PORT (a port 0-65535)")
    return host or "127.0.0.1", p


def _listener():
    """A ServerListener that notes when clients subscribe (``event``, ``last``)."""
    from foxglove.websocket import ServerListener

    class Subscribed(ServerListener):
        def __init__(self):
            self.event, self.last = threading.Event(), 0.0

        def on_subscribe(self, client, channel):
            self.last = time.monotonic()
            self.event.set()

    return Subscribed()


class LiveServer(Observer):
    """An observer of the master that logs each recorded row to a Foxglove WebSocket server.
    ``wait``: seconds to wait at the start for a client to subscribe (None: start at once)."""

    def __init__(self, address: str, name: str, wait: float | None = None):
        try:
            import foxglove
        except ImportError:
            raise ScenarioError(NEEDS) from None
        self.host, self.port = parse_address(address)
        self.name, self.wait = name, wait
        self.listener = _listener()
        logging.getLogger("foxglove.websocket.server").removeFilter(_cut_off)  # this server's failures are shown
        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=f"formation-cosim: {name}", host=self.host, port=self.port,
                                                context=self.context, server_listener=self.listener,
                                                capabilities=[foxglove.Capability.Time])
        except Exception as exc:  # the port is taken, the host is not this machine's
            raise ScenarioError(f"--live {address}: cannot serve there ({exc})") from None
        self.port = self.server.port
        self.channels: dict = {}

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def started(self, master):
        import foxglove

        self.every, self.rows = master.rec_every, master.recorder.rows  # the row the recorder just took
        self.layout = Layout(master.columns, master.column_units, master.column_types, list(master.system.components))
        self.channels = {topic: foxglove.Channel(topic, schema=schema, context=self.context)
                         for topic, schema in self.layout.all_schemas().items()}
        self.edges = AlarmEdges(self.layout)
        if self.wait:
            self._wait_for_client(time.monotonic() + self.wait)

    def _wait_for_client(self, deadline: float) -> None:
        """Until a client has subscribed and sent no other subscription for SETTLE seconds
        (a client subscribes to its panels' topics one after the other), or ``deadline``."""
        ev = self.listener.event
        while time.monotonic() < deadline:  # a Ctrl-C is acted on at the first communication point
            if ev.wait(0.05) and time.monotonic() - self.listener.last >= SETTLE:
                return
        if not ev.is_set():
            logger.warning("%s: no Foxglove client subscribed within %g s; running", self.name, self.wait)

    def communication_point(self, k, t, outs):
        if k % self.every:
            return
        row = self.rows[-1]
        ns = log_time(float(row[0]))
        for topic, msg in self.layout.messages(row):
            self.channels[topic].log(msg, log_time=ns)
        for at, ev in self.edges.feed(row):
            self.channels[TOPIC_ALARMS].log(ev, log_time=log_time(at))
        self.server.broadcast_time(ns)

    def finished(self, error):
        for ch in self.channels.values():  # the next scenario of the command advertises its own
            ch.close()
        self.channels = {}
        return None

    def close(self) -> None:
        """Stop the server: its clients are told, and the command does not wait for one that
        never finished its WebSocket handshake (the SDK's stop would, as long as it keeps its
        socket open): after :data:`STOP_GRACE` its connection is shut down."""
        self.finished(None)
        stopping = threading.Thread(target=self._stop, name="live-stop", daemon=True)
        stopping.start()
        stopping.join(STOP_GRACE)
        if stopping.is_alive():
            logging.getLogger("foxglove.websocket.server").addFilter(_cut_off)  # the line below says it once
            n = hang_up(self.port)
            stopping.join(STOP_GRACE)
            logger.warning("%s: %s", self.url, f"cut off {n} connection(s) that had not finished the WebSocket "
                           f"handshake {STOP_GRACE:g} s after the run" if not stopping.is_alive() else
                           "the server did not stop; going on without it")

    def _stop(self) -> None:
        try:
            self.server.stop()
        except Exception as exc:  # the SDK's own failure: the run's results are written already
            logger.warning("%s: the server did not stop cleanly (%s)", self.url, exc)


def _cut_off(record) -> bool:
    """Not the SDK's line for each connection :func:`hang_up` cut off."""
    return "handshake failed" not in record.getMessage()


def hang_up(port: int) -> int:
    """Shut down this process's TCP connections accepted on ``port`` (Linux: its open sockets
    in /proc/self/fd); the number shut down."""
    import os
    import socket

    n = 0
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return 0
    for fd in fds:
        try:
            if not os.readlink(f"/proc/self/fd/{fd}").startswith("socket:"):
                continue
            copy = os.dup(int(fd))  # a copy: closing it leaves the server's fd
        except (OSError, ValueError):
            continue
        try:
            sock = socket.socket(fileno=copy)
        except OSError:
            os.close(copy)
            continue
        with sock:
            try:
                if sock.type == socket.SOCK_STREAM and sock.family in (socket.AF_INET, socket.AF_INET6) \
                        and sock.getsockname()[1] == port and sock.getpeername():
                    sock.shutdown(socket.SHUT_RDWR)
                    n += 1
            except OSError:  # the listener (no peer), or gone meanwhile
                pass
    return n
