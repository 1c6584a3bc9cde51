"""Logs streamed to disk in chunks, so a process holds only one chunk in memory however long
the run: ``<folder>/<name>.NNNNN.npz``, each with the same columns, read back whole (for
metrics and plots) with ``read_log``. The same ``append(**row)`` interface as the in-memory
log of the batch runner (``autopilot.core.MemoryLog``).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


class ChunkedLog:
    def __init__(self, folder: str | Path, name: str, chunk_rows: int = 2000) -> None:
        if chunk_rows < 1:
            raise ValueError("chunk_rows must be >= 1")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.name = name
        self.chunk_rows = int(chunk_rows)
        for old in self.folder.glob(f"{name}.*.npz"):       # a new run replaces an old log
            old.unlink()
        self._cols: dict[str, list] = {}
        self._rows = 0
        self._chunk = 0
        self.rows_written = 0

    def append(self, **row: Any) -> None:
        if self._rows == 0:
            self._cols = {k: [] for k in row}
        elif row.keys() != self._cols.keys():
            raise ValueError(f"{self.name}: columns changed within a chunk: {sorted(row)}")
        for k, v in row.items():
            self._cols[k].append(v)
        self._rows += 1
        if self._rows >= self.chunk_rows:
            self.flush()

    def flush(self) -> None:
        if not self._rows:
            return
        path = self.folder / f"{self.name}.{self._chunk:05d}.npz"
        np.savez(path, **{k: np.array(v) for k, v in self._cols.items()})
        self.rows_written += self._rows
        self._chunk += 1
        self._cols = {}
        self._rows = 0

    def close(self) -> None:
        self.flush()


def read_log(folder: str | Path, name: str) -> dict[str, np.ndarray]:
    """All chunks of a log, concatenated (columns missing from some chunks are dropped)."""
    paths = sorted(Path(folder).glob(f"{name}.*.npz"))
    if not paths:
        raise FileNotFoundError(f"no log {name!r} in {folder}")
    parts = [dict(np.load(p)) for p in paths]
    keys = set(parts[0]).intersection(*parts[1:])
    return {k: np.concatenate([p[k] for p in parts]) for k in sorted(keys)}
