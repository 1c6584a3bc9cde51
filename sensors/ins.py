"""Inertial navigation system: attitude, body rates and body velocity (DVL-aided), each with
white noise plus a slowly drifting first-order Gauss-Markov bias, and the dead-reckoned
position obtained by integrating J1(measured attitude) x measured velocity, which drifts.

Random numbers, all from the sensor's own Generator, in this order: at construction each
channel's initial bias (3 normals per channel, attitude, gyro, velocity); then per sample, for
each channel, the bias process's block of unit normals when its block is used up (the
``auv.vehicle.processes.GaussMarkov`` scheme: 1024 x 3 at a time; the three channels step
together, so their blocks run out together and are drawn one after the other), then the white
noise (3 per channel). The biases step with the factors e^{-h/T} and sd made by numpy on each
channel's arrays, as ``GaussMarkov.step`` makes them, so the samples are bit for bit those of
stepping GaussMarkov objects. The per-sample arithmetic (bias steps, noise, attitude wrap,
dead reckoning) is one compiled call, ``sensors.ins_kernel.ins_measure``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from auv.vehicle.messages import InsSample, PlantState, adopt

from .base import PeriodicSensor
from .ins_kernel import ins_measure

NOISE_BLOCK = 1024           # unit normals drawn at once per bias process (GaussMarkov's block)


@dataclass(frozen=True)
class ChannelNoise:
    noise_sigma: float       # white-noise standard deviation
    bias_sigma: float        # stationary standard deviation of the Gauss-Markov bias
    bias_T: float            # s, bias time constant


def _factors(c: ChannelNoise, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(e^{-h/T}, sd) of one channel's bias over h (eq 2.16): b' = e^{-h/T} b + sd w with
    sd = B sqrt(T/2 (1 - e^{-2h/T})), B = sigma sqrt(2/T): ``GaussMarkov.from_sigma`` and its
    ``step``, on the channel's 3-arrays."""
    T, sigma = np.full(3, float(c.bias_T)), np.full(3, float(c.bias_sigma))
    B = sigma * np.sqrt(2.0 / T)
    phi = np.exp(-h / T)
    return phi, B * np.sqrt(T / 2.0 * (1.0 - phi ** 2))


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
        for c in self.channels:
            if not c.bias_T > 0:
                raise ValueError("Gauss-Markov time constant T must be > 0")
            if not c.bias_sigma >= 0:
                raise ValueError("Gauss-Markov noise gain B must be >= 0")
        # each bias starts at a draw from its stationary distribution
        self._b = np.array([c.bias_sigma * rng.standard_normal(3) for c in self.channels], dtype=float)
        self._sigma = np.array([float(c.noise_sigma) for c in self.channels])
        self._factor_cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}   # h -> (phi, sd) 3 x 3
        self._blocks = np.empty((0, 3, 3))        # the channels' unit normals: [step, channel, axis]
        self._i = 0
        self._t_prev: float | None = None
        self._pos = np.zeros(3)

    @property
    def biases(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Current (attitude, gyro, velocity) biases, for tests and logs."""
        return tuple(self._b[c].copy() for c in range(3))

    def _step_factors(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        f = self._factor_cache.get(h)
        if f is None:
            if len(self._factor_cache) > 64:      # h takes a few values (k dt differences)
                self._factor_cache.clear()
            pairs = [_factors(c, h) for c in self.channels]
            f = self._factor_cache[h] = (np.array([p for p, _ in pairs]), np.array([q for _, q in pairs]))
        return f

    def measure(self, truth: PlantState) -> InsSample:
        t = truth.t
        if self._t_prev is None:
            self._t_prev = t
            self._pos = truth.position.copy()     # dead reckoning starts at a surveyed point
        h = t - self._t_prev
        if h > 0:
            phi, sd = self._step_factors(h)
            if self._i >= len(self._blocks):      # each channel's block, in channel order,
                self._blocks = np.ascontiguousarray(   # kept as [step, channel, axis]
                    self.rng.standard_normal((3, NOISE_BLOCK, 3)).transpose(1, 0, 2))
                self._i = 0
            noise = self._blocks[self._i]
            self._i += 1
        else:
            phi = sd = noise = self._b             # not read (no bias step)
        w = self.rng.standard_normal(9)           # the 3 channels' white noise, in order
        att, omega, vel = np.empty(3), np.empty(3), np.empty(3)
        pos = self._pos.copy()                    # the sample's own (made read-only there)
        ins_measure(truth.euler, truth.nu, h, self._b, phi, sd, noise, w, self._sigma, pos, att, omega, vel)
        self._pos = pos
        self._t_prev = t
        return adopt(InsSample, t_meas=t, t_avail=t + self.latency, euler=att, omega=omega,
                     velocity=vel, position_dr=pos)
