"""A CAN bus reached over Zenoh: the gateway on the rig and the python-can interface on the
other end.

:class:`CanGateway` (``formation can-gateway``) joins one CAN channel of the machine it runs
on to Zenoh under a key (``rig1/can0``): the frames it reads from the bus go out on
``<key>/bus``, batched (what is queued when it reads goes in one sample), and the frames put on
``<key>/send`` go onto the bus. Each client declares its acceptance filters (python-can's
``can_filters``) on ``<key>/filters/<client>``; the gateway forwards only frames that match one
client's filters (all frames while a client has none). ``<key>/alive`` carries the gateway's
heartbeat (every 100 ms) and counters.

:class:`ZenohCanBus` is a python-can interface (entry point ``can.interface: zenoh``), so any
python-can user runs on a remote bus unchanged: ``can.Bus(interface="zenoh",
channel="rig1/can0@tcp/10.0.2.15:7447")`` (the endpoint after ``@``, or ``connect=[...]``).

As on a real bus, a client also sees the frames the other clients send (the gateway
publishes them after putting them on the bus, marked with their origin; their sender drops
its own). A sample is ``ZCAN`` version, the sender's id (u32), a sequence number (u32, per
sender), the origin (u32: the client whose frames these are, 0 for the bus's) and the
frames: timestamp (f64), arbitration id (u32), flags (extended, remote, error, FD, BRS, ESI),
DLC and data. The receiver counts sequence gaps as ``lost`` and older numbers as
``reordered`` (dropped).
"""

from __future__ import annotations

import json
import logging
import queue
import random
import threading
import time

import can
import zenoh

from .auth import Forged, bus_key, load_key, sign, verify
from .common import BridgeError
from .integrity import Corrupt
from .zcan import SeqCheck, count_corrupt, decode_frames, decode_sample, encode_frames  # noqa: F401 (re-exported)
from .zenoh.protocol import acquire_session, refuse_exposed, release_session, zenoh_config

logger = logging.getLogger(__name__)

MAX_BATCH = 64
ALIVE_S = 0.1
FLUSH_S = 0.0  # extra wait of the flusher for more frames (0: until the sender lets it run)


def _match(msg, filters) -> bool:
    for f in filters:
        if "extended" in f and bool(f["extended"]) != msg.is_extended_id:
            continue
        if (msg.arbitration_id ^ f["can_id"]) & f["can_mask"] == 0:
            return True
    return False


def split_channel(channel: str) -> tuple[str, list]:
    """``rig1/can0@tcp/host:7447,tcp/other:7447`` -> (key, endpoints to connect to)."""
    key, _, eps = str(channel).partition("@")
    if not key or any(c in key for c in "*$?#"):
        raise BridgeError(f"Zenoh CAN channel {channel!r}: expected <key>[@<endpoint>,...], e.g. rig1/can0")
    return key, [e for e in eps.split(",") if e]


class CanGateway:
    """The rig's end: one python-can bus joined to Zenoh under ``key`` (module doc). ``psk``:
    the key of a key file; without one, a gateway reaching beyond loopback refuses to start
    unless ``open_link``."""

    def __init__(self, bus, key: str, listen=(), connect=(), config_file=None, psk: bytes | None = None,
                 open_link: bool = False):
        self.bus, self.key = bus, key
        refuse_exposed(zenoh_config(list(listen), list(connect), config_file, warn=False), psk is not None, open_link,
                       f"join {key} to Zenoh")
        self.keyed, self.bkey = psk is not None, bus_key(psk, key)
        self.sender = random.getrandbits(32) | 1
        self.session = acquire_session(list(listen), list(connect), config_file)
        self.seq = 0
        self._seq_lock = threading.Lock()
        self.filters: dict = {}  # client -> list of filters
        self.rx_frames = self.tx_frames = self.refused = self.malformed = self.corrupt = self.forged = 0
        self.replayed = 0  # with a key file: samples made for another run of this gateway (its id), dropped
        self.check = SeqCheck()
        self._stop = threading.Event()
        self._pub = self.session.declare_publisher(f"{key}/bus")
        self._alive = self.session.declare_publisher(f"{key}/alive")
        self._subs = [self.session.declare_subscriber(f"{key}/send", self._on_send),
                      self.session.declare_subscriber(f"{key}/filters/*", self._on_filters)]
        self._threads = [threading.Thread(target=self._read, daemon=True, name="can gateway rx"),
                         threading.Thread(target=self._heartbeat, daemon=True, name="can gateway alive")]
        for th in self._threads:
            th.start()

    def _on_filters(self, sample):
        client = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind == zenoh.SampleKind.DELETE:
            self.filters.pop(client, None)
            return
        try:
            flt = json.loads(bytes(verify(sample.payload.to_bytes(), self.bkey)))
            self.filters[client] = [{"can_id": int(f["can_id"]), "can_mask": int(f["can_mask"]),
                                     **({"extended": bool(f["extended"])} if "extended" in f else {})} for f in flt]
        except Forged as exc:
            self.forged = count_corrupt(self.forged, "filters", exc)
        except Corrupt as exc:
            self.corrupt = count_corrupt(self.corrupt, "filters", exc)
        except Exception:
            self.malformed += 1

    def _wanted(self, msg) -> bool:
        sets = list(self.filters.values())
        return not sets or any(not f or _match(msg, f) for f in sets)

    def _on_send(self, sample):
        try:
            sender, seq, to, msgs = decode_sample(sample.payload.to_bytes(), self.bkey)
        except Forged as exc:
            self.forged = count_corrupt(self.forged, "frames to send", exc)
            return
        except Corrupt as exc:
            self.corrupt = count_corrupt(self.corrupt, "frames to send", exc)
            return
        except ValueError:
            self.malformed += 1
            return
        if self.keyed and to != self.sender:  # made for another run of this gateway: a replay
            self.replayed += 1
            return
        if not self.check.accept(sender, seq):
            return
        sent = []
        for m in msgs:
            try:
                self.bus.send(m)
                self.tx_frames += 1
                sent.append(m)
            except can.CanError:
                self.refused += 1
        # as on a real bus, the other clients see these frames too (the sender drops its own)
        shown = [m for m in sent if self._wanted(m)]
        if shown:
            self._publish(shown, origin=sender)

    def _read(self):
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(timeout=0.05)
            except Exception:
                if self._stop.is_set():
                    return
                continue
            batch = []
            while msg is not None and len(batch) < MAX_BATCH:  # what is queued goes in one sample
                if self._wanted(msg):
                    batch.append(msg)
                msg = self.bus.recv(timeout=0.0)
            if batch:
                self.rx_frames += len(batch)
                self._publish(batch)

    def _publish(self, msgs, origin: int = 0):
        """One sample on <key>/bus: numbered and put under one lock, so the numbers go out in
        order (the bus reader and the send callback both publish)."""
        with self._seq_lock:
            self.seq += 1
            self._pub.put(encode_frames(self.sender, self.seq, msgs, origin, self.bkey))

    def _heartbeat(self):
        while not self._stop.wait(ALIVE_S):
            self._alive.put(sign(json.dumps({**self.stats(), "gateway": self.sender}).encode(), self.bkey))

    def stats(self) -> dict:
        return {"bus_to_zenoh": self.rx_frames, "zenoh_to_bus": self.tx_frames, "refused": self.refused,
                "malformed": self.malformed, "corrupt": self.corrupt, "forged": self.forged,
                "replayed": self.replayed, "lost": self.check.lost, "reordered": self.check.reordered,
                "clients": len(self.filters)}

    def close(self):
        self._stop.set()
        for th in self._threads:
            th.join(timeout=2.0)
        for s in self._subs:
            s.undeclare()
        self._pub.undeclare()
        self._alive.undeclare()
        release_session(self.session)


class ZenohCanBus(can.BusABC):
    """python-can interface ``zenoh``: the bus of a :class:`CanGateway` (module doc)."""

    def __init__(self, channel, can_filters=None, connect=None, listen=None, config=None, wait=5.0, key_file=None,
                 **kwargs):
        """``wait``: seconds to wait for the gateway's first heartbeat (as opening a missing
        socketcan interface fails, a bus no gateway serves fails: CanInitializationError);
        0: do not wait (``last_alive`` tells when the gateway is heard). ``key_file``: the
        gateway's key file (``formation can-gateway --key-file``): every sample is then
        authenticated, and frames wait for the gateway's first heartbeat before they go."""
        key, eps = split_channel(channel)
        psk = load_key(key_file, f"zenoh CAN channel {channel}: key_file", can.CanInitializationError) \
            if key_file else None
        self.keyed, self.bkey = psk is not None, bus_key(psk, key)
        self.gateway_id = 0  # the gateway's id, from its heartbeat: the sends are made for it
        self.forged, self._gateway_forged, self._heard_forged = 0, None, 0
        connect = list(connect or []) + eps
        self.key = key
        self.channel_info = f"zenoh:{key}" + (f"@{','.join(connect)}" if connect else "")
        self.sender = random.getrandbits(32)
        self.seq = 0
        self.check = SeqCheck()
        self.malformed = self.corrupt = 0
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.session = acquire_session(list(listen or ["tcp/127.0.0.1:0"]), connect, config)
        self._client = f"{self.sender:08x}"
        self._lock, self._pending, self._wake, self._closing = threading.Lock(), [], threading.Event(), False
        self._filters, self._redeclare = can_filters, False
        self._pub = self.session.declare_publisher(f"{key}/send")
        self._sub = self.session.declare_subscriber(f"{key}/bus", self._on_bus)
        self.last_alive = None  # time.monotonic() of the gateway's last heartbeat
        self.gateway_stats: dict = {}  # the counters it carried (lost, refused, clients, ...)
        self._alive = self.session.declare_subscriber(f"{key}/alive", self._on_alive)
        self._flush_thread = threading.Thread(target=self._flusher, daemon=True, name="zenoh can flush")
        self._flush_thread.start()
        super().__init__(channel=channel, can_filters=can_filters, **kwargs)
        self._declare_filters(can_filters)  # also with none (BusABC applies only filters given): "all frames"
        deadline = time.monotonic() + float(wait)
        while self.last_alive is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if float(wait) > 0 and self.last_alive is None:
            self.shutdown()
            raise can.CanInitializationError(f"{self.channel_info}: the gateway never answered: no gateway heard (no "
                                             f"heartbeat on {key}/alive) within {float(wait):g} s")

    def _declare_filters(self, filters):
        self._filters = filters
        flt = [{"can_id": f["can_id"], "can_mask": f["can_mask"],
                **({"extended": f["extended"]} if "extended" in f else {})} for f in (filters or [])]
        self.session.put(f"{self.key}/filters/{self._client}", sign(json.dumps(flt).encode(), self.bkey))

    def _apply_filters(self, filters):
        super()._apply_filters(filters)
        if hasattr(self, "session"):
            self._declare_filters(filters)

    def _on_alive(self, sample):
        try:
            stats = json.loads(bytes(verify(sample.payload.to_bytes(), self.bkey)))
            gateway, forged = int(stats.get("gateway", 0)), int(stats.get("forged", 0))
        except Forged as exc:  # not the gateway's: no sign of its life
            self.forged = count_corrupt(self.forged, "heartbeat", exc)
            return
        except Corrupt as exc:
            self.corrupt = count_corrupt(self.corrupt, "heartbeat", exc)
            return
        except (ValueError, TypeError, AttributeError):
            self.malformed += 1
            return
        now = time.monotonic()
        if self.last_alive is None or now - self.last_alive > 10 * ALIVE_S or gateway != self.gateway_id:
            # first heartbeat, or the gateway is back: a declaration put before the link was up
            # (a forwarded port accepts before the rig listens) or before a restart is lost
            self._redeclare = True
            self._wake.set()
        if self._gateway_forged is None or gateway != self.gateway_id:
            self._gateway_forged = forged
        self.last_alive, self.gateway_stats, self.gateway_id, self._heard_forged = now, stats, gateway, forged

    def _on_bus(self, sample):
        try:
            sender, seq, origin, msgs = decode_sample(sample.payload.to_bytes(), self.bkey)
        except Forged as exc:
            self.forged = count_corrupt(self.forged, "bus frames", exc)
            return
        except Corrupt as exc:
            self.corrupt = count_corrupt(self.corrupt, "bus frames", exc)
            return
        except ValueError:
            self.malformed += 1
            return
        if self.check.accept(sender, seq) and origin != self.sender:  # not our own frames back
            for m in msgs:
                m.channel = self.key
                self._q.put(m)

    def send(self, msg, timeout=None):
        """Frames sent back to back go out as one sample: the flusher thread sends what is
        pending as soon as the sender lets it run (a lockstep master sends its frames of a step
        in one go, then waits), a receive sends it first, and a full batch goes at once."""
        with self._lock:
            self._pending.append(msg)
            full = len(self._pending) >= MAX_BATCH
        if full:
            self._flush()
        else:
            self._wake.set()

    def _flush(self):
        with self._lock:  # numbered and put under one lock: the numbers go out in order
            if self.keyed and not self.gateway_id:
                return  # made for the gateway's id: they wait for its first heartbeat
            batch, self._pending = self._pending, []
            if not batch:
                return
            self.seq += 1
            self._pub.put(encode_frames(self.sender, self.seq, batch, self.gateway_id, self.bkey))

    def _flusher(self):
        while not self._closing:
            self._wake.wait()
            self._wake.clear()
            if FLUSH_S:
                time.sleep(FLUSH_S)
            self._flush()
            if self._redeclare and not self._closing:
                self._redeclare = False
                self._declare_filters(self._filters)

    def _recv_internal(self, timeout):
        self._check_forged()
        self._flush()
        try:
            return self._q.get(timeout=timeout) if timeout is None or timeout > 0 else self._q.get_nowait(), False
        except queue.Empty:
            return None, False

    def _check_forged(self):
        """Someone without the key publishes on this bus (here, or to the gateway, which said so
        in its heartbeat): the bus stops with one error that names it."""
        theirs = self._heard_forged - (self._gateway_forged or 0)
        if self.forged or theirs > 0:
            raise can.CanOperationError(f"{self.channel_info}: {self.forged + max(theirs, 0)} samples failed their "
                                        "authentication tag (someone without the key file publishes on "
                                        f"{self.key}); stopped")

    def stats(self) -> dict:
        return {"lost": self.check.lost, "reordered": self.check.reordered, "malformed": self.malformed,
                "corrupt": self.corrupt, "forged": self.forged}

    def shutdown(self):
        self._flush()
        self._closing = True
        self._wake.set()
        self._flush_thread.join(timeout=1.0)
        try:
            self.session.delete(f"{self.key}/filters/{self._client}")
            for s in (self._sub, self._alive):
                s.undeclare()
            self._pub.undeclare()
        finally:
            release_session(self.session)
            super().shutdown()


def run_gateway(args, emit=None) -> int:
    """``formation can-gateway``: serve a CAN channel until SIGINT/SIGTERM; prints the counters."""
    import sys

    from bridges import options

    from .can.buses import open_bus

    split_channel(args.key)
    for eps, opt in ((args.listen, "--listen"), (args.connect, "--connect")):
        if eps:
            options.endpoints(eps, f"can-gateway {opt}", BridgeError)
    listen = args.listen or ([] if args.zenoh_config else ["tcp/127.0.0.1:7447"])
    psk = load_key(args.key_file, "can-gateway --key-file", BridgeError) if args.key_file else None
    bus = open_bus(args.interface, args.channel)
    try:
        gw = CanGateway(bus, args.key, listen, args.connect or [], args.zenoh_config, psk, args.open)
    except BaseException:
        bus.shutdown()
        raise
    text = (f"can-gateway {args.key}: {args.interface}:{args.channel} <-> Zenoh at "
            f"{', '.join(listen) or 'the endpoints of ' + str(args.zenoh_config)}")
    ready = {"event": "ready", "key": args.key, "interface": args.interface, "channel": args.channel, "listen": listen}
    if emit is not None:
        emit(args, ready, text)
    else:
        print(text, flush=True)
    try:
        while True:
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        gw.close()
        bus.shutdown()
        if emit and getattr(args, "json", False):
            emit(args, {"event": "stopped", "key": args.key, "counts": gw.stats()}, "")
        else:
            print(f"can-gateway {args.key}: {json.dumps(gw.stats())}", file=sys.stderr, flush=True)
    return 0
