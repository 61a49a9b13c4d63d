"""Start-up steps of the CiA 402 transport that write a drive's configuration over SDO and read
it back: the PDO mapping, and what the drive does when the master is lost. ``self`` is the
:class:`bridges.cia402.drive.CiA402Wheels` being started."""

from __future__ import annotations

import logging

from .objects import ABORT_CODES, CST

logger = logging.getLogger("bridges.cia402.drive")


def map_pdos(self, n, d):
    """RPDO1 = controlword, target torque; TPDO1 = statusword, velocity actual value (and
    torque actual value where the drive has 6077), transmission type 1 (every SYNC), written
    over SDO and read back."""
    sync_rx = 1 if self.mode == CST else 255  # CST: applied at the next SYNC; profile torque: on arrival
    want_rx = [0x6040, 0x6071]
    want_tx = [0x6041, 0x606C] + ([0x6077] if 0x6077 in d.object_dictionary else [])
    for idx in want_rx + want_tx:
        if idx not in d.object_dictionary:
            self._refuse(n, f"no {idx:04X}h in its EDS: it cannot be mapped to a PDO")
    for pdos, want, trans in ((d.rpdo, want_rx, sync_rx), (d.tpdo, want_tx, 1)):
        pdos.read()  # the drive's own mapping, over SDO
        pm = pdos[1]
        pm.clear()
        for idx in want:
            pm.add_variable(idx)
        pm.trans_type = trans
        pm.enabled = True
        pm.save()
    d.rpdo.read()
    d.tpdo.read()  # read back
    for pdos, want, trans in ((d.rpdo, want_rx, sync_rx), (d.tpdo, want_tx, 1)):
        pm = pdos[1]
        got = [v.od.index for v in pm.map]
        if got != want or pm.trans_type != trans or not pm.enabled:
            self._refuse(n, f"{'RPDO1' if pdos is d.rpdo else 'TPDO1'} read back as "
                            f"{[hex(i) for i in got]}, transmission type {pm.trans_type}, "
                            f"{'enabled' if pm.enabled else 'disabled'}: not as written")
    d.tpdo[1].add_callback(lambda m, n=n: self._on_tpdo(n, m))

def watch_master(self, n, d):
    """The drive's heartbeat consumer (1016 sub 1) watches this master's heartbeat; 6007 says
    what a lost master means; the drive's own heartbeat (1017) is watched here."""
    o = self.o
    if o.heartbeat_timeout > 0:
        if 0x1016 not in d.object_dictionary:
            logger.warning("%s: %s has no heartbeat consumer (1016): a master that dies leaves it running",
                           self.name, self.drive_name(n))
        else:
            self.restore.setdefault(n, {})[(0x1016, 1)] = d.sdo[0x1016][1].raw
            word = (o.master_node_id << 16) | int(round(o.heartbeat_timeout * 1000))
            d.sdo[0x1016][1].raw = word
            if d.sdo[0x1016][1].raw != word:
                self._refuse(n, "1016 sub 1 (heartbeat consumer) read back differently from what was written")
        if 0x6007 not in d.object_dictionary:
            logger.warning("%s: %s has no 6007 (abort connection option): what it does when the master is "
                           "lost is its own default", self.name, self.drive_name(n))
        else:
            code = ABORT_CODES[o.on_master_loss]
            self.restore.setdefault(n, {})[(0x6007, 0)] = d.sdo[0x6007].raw
            d.sdo[0x6007].raw = code
            if d.sdo[0x6007].raw != code:
                self._refuse(n, "6007 (abort connection option) read back differently from what was written")
    if o.heartbeat_ms and 0x1017 in d.object_dictionary:
        d.sdo[0x1017].raw = o.heartbeat_ms
