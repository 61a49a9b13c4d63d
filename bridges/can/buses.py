"""Buses: python-can by interface name and channel, a replay of a recorded run, a recording wrapper."""

from __future__ import annotations

import threading
import time
import weakref

import can

from ..common import BridgeError

# --- buses -----------------------------------------------------------------------------------


def open_bus(interface: str, channel, start_timeout: float | None = None, **kw) -> can.BusABC:
    """A python-can bus by interface name and channel (socketcan, udp_multicast, virtual, ...).
    ``start_timeout``: on the ``zenoh`` interface (a rig's bus behind ``formation can-gateway``),
    how long to wait for the gateway's first heartbeat unless ``wait`` is given."""
    if interface == "zenoh" and start_timeout is not None:
        kw.setdefault("wait", start_timeout)
    try:
        return can.Bus(interface=interface, channel=channel, **kw)
    except Exception as exc:
        raise BridgeError(f"CAN bus {interface}:{channel} could not be opened: {exc}") from None


_CLAIMS: dict = {}  # (interface, channel) -> {owner name: (weakref to the component, frozenset of ids)}
_CLAIMS_LOCK = threading.Lock()


def claim_ids(interface: str, channel, owner: str, component, ids) -> None:
    """``owner`` (a component of this process) uses these 11-bit ids on ``interface:channel``:
    refused in one line if another component of this process already uses one of them there
    (two drives with one node id, a CAN component's block over a drive's ids, ...). The claim
    ends with :func:`release_ids` or with the component."""
    key, ids = (interface, str(channel)), frozenset(ids)
    with _CLAIMS_LOCK:
        claims = _CLAIMS.setdefault(key, {})
        for other, (ref, theirs) in list(claims.items()):
            if ref() is None:
                del claims[other]
                continue
            both = sorted(ids & theirs)
            if both and other != owner:
                raise BridgeError(f"component '{owner}': CAN id{'s' * (len(both) > 1)} "
                                  f"{', '.join(f'0x{i:03x}' for i in both[:4])}{' ...' * (len(both) > 4)} on "
                                  f"{interface}:{channel} already used by component '{other}' (node ids or base_id "
                                  "given twice?)")
        claims[owner] = (weakref.ref(component), ids)


def release_ids(interface: str, channel, owner: str) -> None:
    with _CLAIMS_LOCK:
        _CLAIMS.get((interface, str(channel)), {}).pop(owner, None)


class ReplayBus(can.BusABC):
    """Plays back the frames a recorded run received (python-can log: .log, .asc, ...); what is
    sent is compared with what was sent then. A received frame is given only once the frames
    recorded before it were sent (a master that drains its queue gets what it got then);
    :meth:`now` is the recorded time of the last frame played."""

    def __init__(self, path, **kw):
        self.channel_info = f"replay of {path}"
        msgs = list(can.LogReader(str(path)))
        self._rx = [m for m in msgs if m.is_rx]
        self._tx = [m for m in msgs if not m.is_rx]
        order = [m.is_rx for m in msgs]  # for each rx: how many tx frames the recording has before it
        self._before, n_tx = [], 0
        for is_rx in order:
            if is_rx:
                self._before.append(n_tx)
            else:
                n_tx += 1
        self._now = msgs[0].timestamp if msgs else 0.0
        self._i = self._j = 0
        self.mismatched_tx = 0
        self.skipped_repeats = 0  # recorded frames the master sent again (start-up): not sent by a replay
        self._first: set = set()  # the frames sent before the first answer
        super().__init__(channel=None, **kw)

    def send(self, msg, timeout=None):
        frame = (msg.arbitration_id, bytes(msg.data))
        # a recorded frame identical to one of the first request's is a start-up repeat (the node
        # was still booting): the replay answers at once, so its master does not repeat it
        while self._j < len(self._tx) and self._key(self._tx[self._j]) != frame and \
                self._key(self._tx[self._j]) in self._first:
            self._j += 1
            self.skipped_repeats += 1
        if self._j < len(self._tx) and self._key(self._tx[self._j]) != frame:
            self.mismatched_tx += 1
        if self._i == 0:
            self._first.add(frame)
        if self._j < len(self._tx):
            self._now = max(self._now, self._tx[self._j].timestamp)
        self._j += 1

    def now(self) -> float:
        return self._now

    @staticmethod
    def _key(m):
        return m.arbitration_id, bytes(m.data)

    def _recv_internal(self, timeout):
        if self._i >= len(self._rx):
            return None, False
        # the recorded start-up repeats stand between the first request and its answer: the
        # replay answers at once, so they are skipped (counted), not waited for
        while self._before[self._i] > self._j < len(self._tx) and self._key(self._tx[self._j]) in self._first:
            self._j += 1
            self.skipped_repeats += 1
        if self._before[self._i] > self._j < len(self._tx):
            return None, False
        m = self._rx[self._i]
        self._i += 1
        self._now = max(self._now, m.timestamp)
        return m, False

    def shutdown(self):
        super().shutdown()


class RecordingBus:
    """Wraps a bus: every frame sent and received goes to a python-can log writer."""

    def __init__(self, bus, path):
        self.bus = bus
        self.writer = can.Logger(str(path))

    def send(self, msg, timeout=None):
        self.bus.send(msg, timeout)
        rec = can.Message(timestamp=time.time(), arbitration_id=msg.arbitration_id, data=msg.data,
                          is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame, dlc=msg.dlc,
                          is_rx=False, channel=msg.channel)
        self.writer.on_message_received(rec)

    def recv(self, timeout=None):
        msg = self.bus.recv(timeout)
        if msg is not None:
            msg.is_rx = True
            self.writer.on_message_received(msg)
        return msg

    def shutdown(self):
        self.writer.stop()
        self.bus.shutdown()
