"""Inertial navigation system: attitude, body rates and body velocity (DVL-aided), each with
white noise plus a slowly drifting first-order Gauss-Markov bias, and the dead-reckoned
position obtained by integrating J1(measured attitude) x measured velocity, which drifts.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle.kinematics import J1, wrap_angle
from vehicle.messages import InsSample, PlantState
from vehicle.processes import GaussMarkov

from .base import PeriodicSensor


@dataclass(frozen=True)
class ChannelNoise:
    noise_sigma: float       # white-noise standard deviation
    bias_sigma: float        # stationary standard deviation of the Gauss-Markov bias
    bias_T: float            # s, bias time constant


class Ins(PeriodicSensor):
    kind = "ins"

    def __init__(self, rng: np.random.Generator, rate_hz: float = 50.0,
                 attitude: ChannelNoise = ChannelNoise(0.002, 0.002, 600.0),
                 gyro: ChannelNoise = ChannelNoise(0.001, 0.0005, 600.0),
                 velocity: ChannelNoise = ChannelNoise(0.01, 0.005, 600.0),
                 latency: float = 0.0, dropout: float = 0.0) -> None:
        super().__init__(rate_hz, rng, dropout)
        self.latency = float(latency)
        self.channels = (attitude, gyro, velocity)
        # each bias starts at a draw from its stationary distribution
        self._bias = [GaussMarkov.from_sigma(np.full(3, c.bias_T), np.full(3, c.bias_sigma), rng,
                                             b0=c.bias_sigma * rng.standard_normal(3))
                      for c in self.channels]
        self._t_prev: float | None = None
        self._pos = np.zeros(3)

    @property
    def biases(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Current (attitude, gyro, velocity) biases, for tests and logs."""
        return tuple(b.b.copy() for b in self._bias)

    def measure(self, truth: PlantState) -> InsSample:
        t = truth.t
        if self._t_prev is None:
            self._t_prev = t
            self._pos = truth.position.copy()     # dead reckoning starts at a surveyed point
        h = t - self._t_prev
        if h > 0:
            for b in self._bias:
                b.step(h)
        white = [c.noise_sigma * self.rng.standard_normal(3) for c in self.channels]
        att = wrap_angle(truth.euler + self._bias[0].b + white[0])
        omega = truth.nu[3:] + self._bias[1].b + white[1]
        vel = truth.nu[:3] + self._bias[2].b + white[2]
        if h > 0:
            self._pos = self._pos + J1(np.asarray(att)) @ vel * h
        self._t_prev = t
        return InsSample(t_meas=t, t_avail=t + self.latency, euler=np.asarray(att), omega=omega,
                         velocity=vel, position_dr=self._pos.copy())
