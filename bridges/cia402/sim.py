"""Two simulated CiA 402 drives (right and left wheel) and the robot body they drive, built on
``canopen``'s LocalNode with the shipped EDS (``drive.eds``): the SDO server, NMT slave,
the PDOs mapped in the EDS and the CiA 402 state machine on the controlword. In cyclic
synchronous torque (6060 = 10) and Operation Enabled, each drive applies the target torque of
its last RPDO on SYNC; the pair then steps the body once and each drive sends its TPDO
(statusword, velocity actual value, torque actual value). A fault (``fault_at``) sets the
statusword's fault state and the error code 0x603F, and sends an EMCY."""

from __future__ import annotations

import struct
import sys
import threading
from pathlib import Path

import canopen

from formation_law.params import RobotParams

from ..wheelbase import Body, serve_simulated_pair
from .states import OPERATION_ENABLED, STATUS, SWITCH_ON_DISABLED, next_state

EDS = Path(__file__).with_name("drive.eds")
OVERCURRENT = 0x2310  # CiA 301 error code: continuous over-current


class Drive:
    """One simulated drive: its LocalNode and its CiA 402 state."""

    def __init__(self, network, node_id: int, stuck: bool = False):
        self.stuck = stuck  # ignores the controlword (never leaves Switch On Disabled)
        self.node = canopen.LocalNode(node_id, str(EDS))
        network.add_node(self.node)
        self.node.rpdo.read(from_od=True)
        self.node.tpdo.read(from_od=True)
        self.state = SWITCH_ON_DISABLED
        self.torque_pm = 0  # target torque, per mille of the rated torque
        self.increments = int(self.node.object_dictionary[0x608F][1].default)
        self.rated = int(self.node.object_dictionary[0x6076].default)  # mN m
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
            self.node.set_data(0x6061, 0, data, check_writable=False)  # the mode is displayed as set
        elif index == 0x6071:
            self.torque_pm = struct.unpack("<h", data)[0]

    def _on_rpdo(self, pdo_map):
        if self.node.nmt.state == "OPERATIONAL":
            self._control(pdo_map["Controlword"].raw)
            self.torque_pm = pdo_map["Target torque"].raw

    def mode(self) -> int:
        return struct.unpack("<b", self.node.get_data(0x6061, 0))[0]

    def applied(self) -> float:
        """The motor torque this drive applies now [N m]."""
        if self.state != OPERATION_ENABLED or self.mode() != 10 or self.node.nmt.state != "OPERATIONAL":
            return 0.0
        return self.torque_pm / 1000.0 * self.rated / 1000.0

    def fault(self, code: int):
        self.state = "FAULT"
        self.node.set_data(0x603F, 0, struct.pack("<H", code), check_writable=False)
        self._publish()
        self.node.emcy.send(code, 0x01)

    def send_tpdo(self, rev_per_s: float, torque: float):
        if self.node.nmt.state != "OPERATIONAL":
            return
        t = self.node.tpdo[1]
        t["Statusword"].raw = STATUS[self.state]
        t["Velocity actual value"].raw = int(round(rev_per_s * self.increments))
        t["Torque actual value"].raw = int(round(torque * 1e6 / self.rated))
        t.transmit()


class SimulatedCiA402Pair:
    """The pair on ``bus`` (right, left node ids), see the module doc."""

    def __init__(self, bus, node_ids=(2, 3), robot: RobotParams = RobotParams(), dt: float = 0.01,
                 x0=(0.0, 0.0, 0.0, 0.0, 0.0), gear_ratio: float = 1.0, direction=(1, 1),
                 fault_at: float | None = None, fault_node: int | None = None, stuck: int | None = None):
        self.network = canopen.Network(bus)
        self.network.connect()
        self.drives = {n: Drive(self.network, n, stuck=n == stuck) for n in node_ids}
        self.node_r, self.node_l = node_ids
        self.dt = dt
        self.body = Body(robot, dt, x0, gear_ratio, direction)
        self.fault_at, self.fault_node = fault_at, fault_node if fault_node is not None else node_ids[0]
        self.steps = 0
        self.applied: list = []  # per SYNC: (t, right, left motor torque applied)
        self._lock = threading.Lock()
        self.network.subscribe(0x80, self._on_sync)

    @property
    def t(self) -> float:
        return self.steps * self.dt

    def _on_sync(self, cob_id, data, timestamp):
        with self._lock:
            if self.fault_at is not None and self.t >= self.fault_at - 1e-9:
                self.drives[self.fault_node].fault(OVERCURRENT)
                self.fault_at = None
            tm = (self.drives[self.node_r].applied(), self.drives[self.node_l].applied())
            if not any(d.node.nmt.state == "OPERATIONAL" for d in self.drives.values()):
                return  # nothing runs: no step, no TPDO
            self.applied.append((self.t, *tm))
            vel = self.body.step(*tm)
            self.steps += 1
            for node, v, torque in zip((self.node_r, self.node_l), vel, tm):
                self.drives[node].send_tpdo(v, torque)

    def close(self):
        self.network.disconnect()


def main(argv=None) -> int:
    """``python -m bridges.cia402.sim --interface socketcan --channel vcan0``: the pair in a
    process of its own (``--boot-delay 20``: it comes up 20 s later, with its boot-up message)."""
    def make(bus, a):
        pair = SimulatedCiA402Pair(bus, tuple(a.nodes), x0=tuple(a.x0), fault_at=a.fault_at, fault_node=a.fault_node)
        for d in pair.drives.values():  # CiA 301 power-on: boot-up message, then pre-operational (heartbeat per 1017h)
            d.node.nmt.send_command(0x81)
            d.node.nmt.send_command(0x80)
        return pair

    return serve_simulated_pair("cia402", make, argv, (2, 3))


if __name__ == "__main__":
    sys.exit(main())
