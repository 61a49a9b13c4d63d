"""Sensor noise and actuator disturbance on one robot's channels: seeded, zero-mean Gaussian.

The draw of step k is a pure function of (seed, stream, k): the steps are drawn in blocks of
BLOCK rows, block b from ``SeedSequence([seed, stream, b])`` (PCG64), each row holding all nine
channels (X, Y, theta, v, w, L, Psi; tau_v, tau_w) whatever their deviations, so changing
one channel's deviation never changes another's noise, and a run continued from a saved state
(the step counter is the whole state) draws what it would have drawn.

Zero deviations everywhere: nothing is drawn and nothing is added (the noise-free numbers
stay bit for bit what they were).
"""

from __future__ import annotations

import numpy as np

SENSORS = ("x", "y", "theta", "v", "w", "L", "psi")
ACTUATORS = ("tau_v", "tau_w")
BLOCK = 256


class ChannelNoise:
    """The noise of one robot: ``sensor_std`` (7, units of the channels), ``actuator_std``
    (2: N, N.m); ``stream`` tells robots apart under one seed."""

    def __init__(self, seed: int, stream: int, sensor_std, actuator_std=(0.0, 0.0)):
        self.seed, self.stream = int(seed), int(stream)
        if self.seed < 0 or self.stream < 0:
            raise ValueError(f"noise seed and stream must be >= 0, got {seed}, {stream}")
        self.sensor_std = tuple(float(s) for s in sensor_std)
        self.actuator_std = tuple(float(s) for s in actuator_std)
        if len(self.sensor_std) != 7 or len(self.actuator_std) != 2:
            raise ValueError("7 sensor and 2 actuator deviations expected")
        if any(not s >= 0.0 or s == float("inf") for s in self.sensor_std + self.actuator_std):
            raise ValueError(f"noise deviations must be finite and >= 0, got {self.sensor_std + self.actuator_std}")
        self.on_sensors = any(self.sensor_std)
        self.on_actuators = any(self.actuator_std)
        self._block, self._rows = -1, None

    def _row(self, k: int):
        b, i = divmod(int(k), BLOCK)
        if b != self._block:
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence([self.seed, self.stream, b])))
            self._rows, self._block = rng.standard_normal((BLOCK, 9)), b
        return self._rows[i]

    def sensors(self, k: int, values) -> tuple:
        """``values`` (7) as measured at step k."""
        if not self.on_sensors:
            return tuple(values)
        row = self._row(k)
        return tuple(v + float(row[j]) * s if s else v for j, (v, s) in enumerate(zip(values, self.sensor_std)))

    def actuators(self, k: int, tau) -> tuple:
        """The torque (2) the plant receives at step k: ``tau`` plus the disturbance."""
        if not self.on_actuators:
            return tuple(tau)
        row = self._row(k)
        return tuple(v + float(row[7 + j]) * s if s else v for j, (v, s) in enumerate(zip(tau, self.actuator_std)))
