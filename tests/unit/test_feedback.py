"""Fresh feedback from drives on their own clock (bridges.wheelbase.Feedback) against
synthetic samples with known answers: a velocity ramp, a clock that is set by the test."""


import can
import pytest

from bridges.common import BridgeProtocolError, BridgeTimeout, Counters
from bridges.wheelbase import CAN_ERR_BUSOFF, Feedback


class Owner:  # what Feedback reads of its plant (a stand-in inside this unit test)
    name, nodes, side, t = "plant", (0, 1), {0: "right", 1: "left"}, 0.0

    def __init__(self):
        self.counters = Counters()

    def drive_name(self, n):
        return f"drive {n} ({self.side[n]} wheel)"


class Clock:
    def __init__(self):
        self.now = 1000.0

    def __call__(self):
        return self.now


def ramp(fb, clock, times, slope=2.0):
    for ts in times:
        for n in (0, 1):
            fb.sample(n, slope * ts, ts)


def test_the_newest_sample_is_carried_along_the_slope_of_the_last_two_to_the_next_command():
    clock = Clock()
    fb = Feedback(Owner(), None, 10, None, clock)
    ramp(fb, clock, [1000.000, 1000.010, 1000.005])  # one arrives out of order: the newest counts
    clock.now = 1000.016
    assert fb.value(0, False) == pytest.approx(2000.02)
    # v = 2 t exactly: carried to now + lead (2 ms) it is the ramp's value there
    assert fb.value(0, True, 0.002) == pytest.approx(2.0 * 1000.018, abs=1e-9)
    # never carried further than two sample intervals (a drive gone quiet is not invented)
    clock.now = 1000.5
    assert fb.value(0, True, 0.0) == pytest.approx(2.0 * 1000.030, abs=1e-9)


def test_stale_samples_warn_once_per_drive_and_stop_the_run_after_stale_steps_in_a_row(caplog):
    clock = Clock()
    owner = Owner()
    fb = Feedback(owner, None, 3, None, clock)
    ramp(fb, clock, [1000.0])
    clock.now = 1000.005
    assert fb.check(0.0, 0.01)[0] == pytest.approx(0.005)  # under two loop periods: fresh
    clock.now = 1000.05  # 50 ms old: stale
    fb.check(0.01, 0.01)
    fb.check(0.02, 0.01)
    assert owner.counters.stale_samples == 4 and sum("feedback" in r.getMessage() for r in caplog.records) == 2
    with pytest.raises(BridgeTimeout, match=r"drive 0 \(right wheel\): feedback older than max_age 0.02 s for 3"):
        fb.check(0.03, 0.01)
    ramp(fb, clock, [1000.049])  # a fresh sample resets the streak
    assert max(fb.check(0.04, 0.01).values()) < 0.002


def test_a_silent_drive_stops_the_run_after_two_heartbeat_periods_and_bus_off_at_once():
    clock = Clock()
    fb = Feedback(Owner(), None, 10, 0.1, clock)
    ramp(fb, clock, [1000.0])
    fb.reset()
    fb.heartbeat(0, 1000.15)
    fb.heartbeat(1, 1000.0)
    clock.now = 1000.19
    fb.check_heartbeats(0.0)  # 0.19 s < 2 periods
    clock.now = 1000.21
    with pytest.raises(BridgeTimeout, match=r"drive 1 \(left wheel\): no heartbeat for 0.21 s .*silent"):
        fb.check_heartbeats(0.0)
    fb2 = Feedback(Owner(), None, 10, None, clock)
    fb2.error_frame(can.Message(arbitration_id=0x04, is_error_frame=True), "vcan0")  # controller problem
    assert fb2.fault is None and fb2.error_frames == 1
    fb2.error_frame(can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True), "vcan0")
    assert isinstance(fb2.fault, BridgeProtocolError) and "bus vcan0 is bus-off" in str(fb2.fault)
