"""Two simulated CiA 402 drives (right and left wheel) and the robot body they drive, built on
``canopen``'s LocalNode from an EDS (the shipped ``drive.eds``, or a vendor's): the SDO
server, NMT slave and heartbeat producer (1017), the PDOs as the master maps them over SDO (read
again at each NMT start), and the CiA 402 state machine on the controlword.

Free-running (the default), as the hardware: the wheel dynamics run at ``physics_hz`` (1 kHz)
on the drives' own clock; in cyclic synchronous torque (6060 = 10) the target torque of the
last RPDO is applied at the next SYNC, in profile torque (4) when it arrives; each SYNC is
answered with the TPDO (statusword, velocity actual value sampled at the SYNC, torque actual
value). The heartbeat consumer (1016) watches the master's heartbeat: when it is missed for the
consumer time while operation is enabled, the drive sends EMCY 8130h (heartbeat error) and does
what 6007 says (1 fault, 2 disable voltage, 3 quick stop): no torque. With ``clock =
"lockstep"`` the body steps once per SYNC instead (bit-exact comparisons). A fault
(``fault_at``) sets the statusword's fault state and the error code 603F, and sends an EMCY."""

from __future__ import annotations

import struct
import sys
import threading
import time
from pathlib import Path

import can
import canopen

from formation_law.params import RobotParams

from ..wheelbase import CAN_ERR_BUSOFF, Body, serve_simulated_pair
from .states import FAULT, OPERATION_ENABLED, QUICK_STOP, STATUS, SWITCH_ON_DISABLED, next_state

EDS = Path(__file__).with_name("drive.eds")
OVERCURRENT = 0x2310  # CiA 301 error code: continuous over-current


HEARTBEAT_ERROR = 0x8130  # CiA 301 EMCY: life guard or heartbeat error
RATED_MNM, INCREMENTS = 1000, 4096  # a vendor EDS without 6076 / 608F: the drive's own values


class Drive:
    """One simulated drive: its LocalNode and its CiA 402 state."""

    def __init__(self, network, node_id: int, stuck: bool = False, eds=EDS, rated_mnm: int = RATED_MNM,
                 increments: int = INCREMENTS):
        self.stuck = stuck  # ignores the controlword (never leaves Switch On Disabled)
        self.node = canopen.LocalNode(node_id, str(eds))
        network.add_node(self.node)
        od = self.node.object_dictionary
        self.node.rpdo.read(from_od=True)
        self.node.tpdo.read(from_od=True)
        self.state = SWITCH_ON_DISABLED
        self.torque_pm = 0  # target torque, per mille of the rated torque
        self.latched_pm = 0  # the target applied (CST: latched at SYNC)
        self.increments = int(od[0x608F][1].default) if 0x608F in od else increments
        self.rated = int(od[0x6076].default) if 0x6076 in od else rated_mnm  # mN m
        self.consumer = (None, 0.0)  # (master node id, consumer time [s]) from 1016 sub 1
        self.master_heard = None  # when the master's heartbeat was last received
        self.abort_code = 3  # 6007 (quick stop unless written)
        self.nmt_seen = None
        self.mode_value = 0
        self.silent = False  # lost power: sends nothing
        self._publish()
        self.node.add_write_callback(self._on_write)
        self.node.rpdo[1].add_callback(self._on_rpdo)

    def _publish(self):
        self.node.set_data(0x6041, 0, struct.pack("<H", STATUS[self.state]), check_writable=False)

    def _control(self, word: int):
        if not self.stuck:
            self.state = next_state(self.state, word)
        self._publish()

    def _on_write(self, index, subindex, od, data):
        if index == 0x6040:
            self._control(struct.unpack("<H", data)[0])
        elif index == 0x6060:
            self.mode_value = struct.unpack("<b", data)[0]
            self.node.set_data(0x6061, 0, data, check_writable=False)  # the mode is displayed as set
        elif index == 0x6071:
            self.torque_pm = struct.unpack("<h", data)[0]
        elif index == 0x1016 and subindex == 1:
            word = struct.unpack("<I", data)[0]
            self.consumer = ((word >> 16) & 0x7F, (word & 0xFFFF) / 1000.0)
            self.master_heard = None  # the consumer starts with the first heartbeat it receives
        elif index == 0x6007:
            self.abort_code = struct.unpack("<h", data)[0]

    def _on_rpdo(self, pdo_map):
        if self.node.nmt.state == "OPERATIONAL":
            self._control(pdo_map[0x6040].raw)
            self.torque_pm = pdo_map[0x6071].raw
            if self.mode_value == 4:  # profile torque: applied on arrival
                self.latched_pm = self.torque_pm

    def mode(self) -> int:
        return struct.unpack("<b", self.node.get_data(0x6061, 0))[0]

    def operational(self) -> bool:
        """NMT operational; at each NMT start the PDO mapping the master wrote is read again."""
        state = self.node.nmt.state
        if state == "OPERATIONAL" and self.nmt_seen != "OPERATIONAL":
            self.node.rpdo.read(from_od=False)
            self.node.tpdo.read(from_od=False)
        self.nmt_seen = state
        return state == "OPERATIONAL"

    def applied(self) -> float:
        """The motor torque this drive applies now [N m]."""
        if self.state != OPERATION_ENABLED or self.mode() not in (4, 10) or self.node.nmt.state != "OPERATIONAL":
            return 0.0
        return self.latched_pm / 1000.0 * self.rated / 1000.0

    def fault(self, code: int):
        self.state = FAULT
        if 0x603F in self.node.object_dictionary:
            self.node.set_data(0x603F, 0, struct.pack("<H", code), check_writable=False)
        self._publish()
        self.node.emcy.send(code, 0x01)

    def watch(self, now: float):
        """The heartbeat consumer: the master missed for the consumer time -> EMCY, 6007."""
        master, span = self.consumer
        if master is None or span <= 0 or self.master_heard is None or now - self.master_heard <= span:
            return
        self.master_heard = None
        if self.state == OPERATION_ENABLED:
            self.state = {1: FAULT, 2: SWITCH_ON_DISABLED}.get(self.abort_code, QUICK_STOP)
            self._publish()
        self.node.emcy.send(HEARTBEAT_ERROR, 0x11)

    def send_tpdo(self, rev_per_s: float, torque: float):
        if self.node.nmt.state != "OPERATIONAL" or self.silent:
            return
        t = self.node.tpdo[1]
        t[0x6041].raw = STATUS[self.state]
        t[0x606C].raw = int(round(rev_per_s * self.increments))
        if any(v.od.index == 0x6077 for v in t.map):
            t[0x6077].raw = int(round(torque * 1e6 / self.rated))
        t.transmit()


class SimulatedCiA402Pair:
    """The pair on ``bus`` (right, left node ids), see the module doc."""

    def __init__(self, bus, node_ids=(2, 3), robot: RobotParams = RobotParams(), dt: float = 0.01,
                 x0=(0.0, 0.0, 0.0, 0.0, 0.0), gear_ratio: float = 1.0, direction=(1, 1),
                 fault_at: float | None = None, fault_node: int | None = None, stuck: int | None = None,
                 clock: str = "free", physics_hz: float = 1000.0, eds=EDS, rated_mnm: int = RATED_MNM,
                 increments: int = INCREMENTS, silent_at: float | None = None, bus_off_at: float | None = None):
        if clock not in ("free", "lockstep"):
            raise ValueError(f"clock: 'free' or 'lockstep', got {clock!r}")
        self.network = canopen.Network(bus)
        self.network.connect()
        self.drives = {n: Drive(self.network, n, stuck=n == stuck, eds=eds, rated_mnm=rated_mnm,
                                increments=increments) for n in node_ids}
        self.node_r, self.node_l = node_ids
        self.clock = clock
        self.dt = dt if clock == "lockstep" else 1.0 / physics_hz
        self.body = Body(robot, self.dt, x0, gear_ratio, direction)
        self.vel = (0.0, 0.0)
        self.fault_at, self.fault_node = fault_at, fault_node if fault_node is not None else node_ids[0]
        self.steps = self.syncs = 0
        self.silent_at, self.bus_off_at = silent_at, bus_off_at  # [s] after the first NMT start
        self.started_at = None
        self.applied: list = []  # per SYNC: (t, right, left motor torque applied)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.network.subscribe(0x80, self._on_sync)
        for m in range(1, 128):  # any master's heartbeat feeds a consumer that watches that node
            if m not in self.drives:
                self.network.subscribe(0x700 + m, self._on_heartbeat)
        self._t0 = time.perf_counter()
        self._thread = None
        if clock == "free":
            self._thread = threading.Thread(target=self._tick, daemon=True, name="cia402 sim clock")
            self._thread.start()

    @property
    def t(self) -> float:
        return self.syncs * 0.01 if self.clock == "free" else self.steps * self.dt

    def _on_heartbeat(self, cob_id, data, timestamp):
        now = time.perf_counter()
        for d in self.drives.values():
            if d.consumer[0] == cob_id - 0x700:
                d.master_heard = now

    def _torques(self):
        return self.drives[self.node_r].applied(), self.drives[self.node_l].applied()

    def _tick(self):
        while not self._stop.is_set():
            now = time.perf_counter()
            target = int((now - self._t0) / self.dt)
            with self._lock:
                if target - self.steps > 100:
                    self.steps = target - 100
                tm = self._torques()
                while self.steps < target:
                    self.vel = self.body.step(*tm)
                    self.steps += 1
                for d in self.drives.values():
                    d.watch(now)
                self._faults(now)
            time.sleep(max(0.0, self._t0 + (self.steps + 1) * self.dt - time.perf_counter()))

    def _faults(self, now):
        """Free-running: the fault node falls silent (``silent_at``), or an error frame reports
        bus-off (``bus_off_at``), that long after the drives were started."""
        if self.started_at is None:
            if any(d.node.nmt.state == "OPERATIONAL" for d in self.drives.values()):
                self.started_at = now
            return
        since = now - self.started_at
        if self.silent_at is not None and since >= self.silent_at:
            self.silent_at = None
            d = self.drives[self.fault_node]
            d.node.nmt.stop_heartbeat()
            d.silent = True
        if self.bus_off_at is not None and since >= self.bus_off_at:
            self.bus_off_at = None
            self.network.bus.send(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, dlc=8,
                                              data=bytes(8)))

    def _on_sync(self, cob_id, data, timestamp):
        with self._lock:
            if self.fault_at is not None and self.t >= self.fault_at - 1e-9:
                self.drives[self.fault_node].fault(OVERCURRENT)
                self.fault_at = None
            if not any([d.operational() for d in self.drives.values()]):
                return  # nothing runs: no step, no TPDO
            for d in self.drives.values():
                if d.mode_value != 4:
                    d.latched_pm = d.torque_pm  # CST: the target of the last RPDO, from this SYNC on
            tm = self._torques()
            self.applied.append((self.t, *tm))
            if self.clock == "lockstep":
                self.vel = self.body.step(*tm)
                self.steps += 1
            self.syncs += 1
            for node, v, torque in zip((self.node_r, self.node_l), self.vel, tm):
                self.drives[node].send_tpdo(v, torque)

    def close(self):
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.network.disconnect()


def main(argv=None) -> int:
    """``python -m bridges.cia402.sim --interface socketcan --channel vcan0``: the pair in a
    process of its own (``--boot-delay 20``: it comes up 20 s later, with its boot-up message)."""
    def extra(ap):
        ap.add_argument("--lockstep", action="store_true", help="step once per SYNC (bit-exact comparisons)")
        ap.add_argument("--eds", default=str(EDS), help="the drives' EDS (a vendor's, say)")
        ap.add_argument("--rated-torque-mnm", type=int, default=RATED_MNM, help="without 6076 in the EDS")
        ap.add_argument("--increments", type=int, default=INCREMENTS, help="per motor revolution, without 608F")
        ap.add_argument("--silent-at", type=float, help="the fault node falls silent this long after NMT start [s]")
        ap.add_argument("--bus-off-at", type=float, help="an error frame reporting bus-off, this long after NMT start")

    def make(bus, a):
        pair = SimulatedCiA402Pair(bus, tuple(a.nodes), x0=tuple(a.x0), fault_at=a.fault_at, fault_node=a.fault_node,
                                   clock="lockstep" if a.lockstep else "free", eds=a.eds,
                                   rated_mnm=a.rated_torque_mnm, increments=a.increments, silent_at=a.silent_at,
                                   bus_off_at=a.bus_off_at)
        for d in pair.drives.values():  # CiA 301 power-on: boot-up message, then pre-operational (heartbeat per 1017h)
            d.node.nmt.send_command(0x81)
            d.node.nmt.send_command(0x80)
        return pair

    return serve_simulated_pair("cia402", make, argv, (2, 3), extra)


if __name__ == "__main__":
    sys.exit(main())
