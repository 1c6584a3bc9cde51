"""Recorded outputs of the code before a rewrite, one recording per kind of machine.

The same code does not give the same last bits on every CPU: numpy picks its SIMD loops
(sin, cos, exp, ...) by the CPU's features, and OpenBLAS (numpy's matmul, pinv, solve) its
kernels by the CPU model, and they round differently. Measured: the code of 625a81c run on an
AMD EPYC without AVX-512 differs from its recording made on the machine of the first sessions
by up to 4.4e-16 in the INS samples, 2.9e-11 in the PCH laws' H_s, and in 28 of the plant
recorder's 58 arrays. So a "bit for bit the same as before" test compares with the old code's
output *on this kind of machine*.

A recording is ``NAME.SUFFIX`` (the first one, made before fingerprints, serving every machine
kind that has no recording of its own) or ``NAME.<fingerprint>.SUFFIX``, where the fingerprint
(``numerics_fingerprint``) is a digest of what those CPU-dependent routines give on fixed
inputs. On a machine kind without its own recording the comparison with the first one is
within a tolerance, with a warning that says how to record one (each recorder's docstring).
"""
from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

import numpy as np


def numerics_fingerprint() -> str:
    """12 hex digits naming how this machine rounds numpy's SIMD functions and OpenBLAS's
    products and factorisations (the same digits on every machine that rounds them alike)."""
    x = np.linspace(-7.0, 7.0, 4099) * np.e
    A = np.sin(np.arange(36.0) * 0.7).reshape(6, 6) + 3.0 * np.eye(6)
    B = np.cos(np.arange(24.0) * 1.3).reshape(6, 4)
    parts = [np.sin(x), np.cos(x), np.exp(x / 3.0), np.log1p(np.abs(x)), np.arctan2(x, 1.5 - x),
             np.tanh(x), np.sqrt(np.abs(x)), np.power(np.abs(x), 0.7),
             A @ A, A @ x[:6], B.T @ A, np.linalg.pinv(B), np.linalg.solve(A, x[:6]),
             np.linalg.inv(A), np.linalg.cholesky(A @ A.T), (A[:3, :3] @ x[:3])]
    h = hashlib.sha256()
    for p in parts:
        h.update(np.ascontiguousarray(p, dtype=float).tobytes())
    return h.hexdigest()[:12]


def recording(path: Path) -> tuple[Path, bool]:
    """The recording for this machine: ``(file, own)``; ``own`` is False when this machine kind
    has none and the first recording (``path``) stands in for it."""
    own = path.with_name(f"{path.stem}.{numerics_fingerprint()}{path.suffix}")
    return (own, True) if own.is_file() else (path, False)


def array_stats(a: np.ndarray) -> list[float]:
    """(sum, sum of |x|, max |x|) over the finite entries: what a recording kept as hashes
    also keeps, to be compared within a tolerance on another kind of machine."""
    f = np.asarray(a, dtype=float)
    f = f[np.isfinite(f)]
    return [float(f.sum()), float(np.abs(f).sum()), float(np.abs(f).max(initial=0.0))]


def stats_close(a: list[float], b: list[float], rel: float) -> bool:
    scale = max(1.0, b[1])
    return all(abs(x - y) <= rel * scale for x, y in zip(a, b))


def stand_in_warning(path: Path, how: str) -> None:
    warnings.warn(f"{path.name}: no recording made on this kind of machine (numerics fingerprint "
                  f"{numerics_fingerprint()}); compared with the first recording within a "
                  f"tolerance instead of bit for bit. To record one: {how}", stacklevel=2)
