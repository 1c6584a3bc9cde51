"""The log's writer thread (auv/hil/log.py) writes the same files as the synchronous log: same
chunks in the same order, same columns, values and dtypes; a full queue makes the producer
wait instead of dropping; an error on the writer thread is raised by ``close()``. Speed is
bench_hil.py's (its stall breakdown), not asserted here."""
from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from auv.hil.log import ChunkedLog, column_array, read_log


def _rows(n: int, seed: int = 7):
    """Rows of every kind a log holds: floats, ints, bools, vectors, and a column whose type
    changes from int to float part-way (its pieces disagree in dtype)."""
    rng = np.random.default_rng(seed)
    for k in range(n):
        yield {"t": 0.0025 * k, "tick": k, "safe": bool(k % 7 == 0),
               "eta": rng.normal(size=6), "u": rng.normal(size=4),
               "mixed": k if k < 500 else k + 0.5}


def _files(folder, name):
    return sorted(p.name for p in folder.glob(f"{name}.*.npz"))


@pytest.mark.parametrize("max_queued", [1, 4])
def test_the_writer_thread_writes_the_same_files_as_the_synchronous_log(tmp_path, max_queued):
    sync, bg = tmp_path / "sync", tmp_path / "bg"
    a = ChunkedLog(sync, "x", chunk_rows=230)
    b = ChunkedLog(bg, "x", chunk_rows=230, max_queued=max_queued)
    b.start_writer()
    assert any(t.name == "log-x" for t in threading.enumerate())
    for row in _rows(2000):
        a.append(**row)
        b.append(**row)
    a.close()
    b.close()
    assert not any(t.name == "log-x" for t in threading.enumerate())   # joined
    assert _files(sync, "x") == _files(bg, "x") and len(_files(bg, "x")) == 9   # 8 full + 1
    for name in _files(sync, "x"):
        za, zb = np.load(sync / name), np.load(bg / name)
        assert sorted(za.files) == sorted(zb.files)
        for k in za.files:
            assert za[k].dtype == zb[k].dtype and za[k].shape == zb[k].shape, (name, k)
            assert np.array_equal(za[k], zb[k]), (name, k)
    back = read_log(bg, "x")
    assert np.array_equal(back["tick"], np.arange(2000))                # every row, in order
    assert b.rows_written == 2000 and b.stats()["writer_thread"]
    assert back["mixed"].dtype == np.float64                            # chunk 0 int, later float
    assert np.load(bg / "x.00000.npz")["mixed"].dtype == np.int64


def test_a_full_queue_makes_the_producer_wait_and_drops_nothing(tmp_path):
    log = ChunkedLog(tmp_path, "x", chunk_rows=5, max_queued=1)
    log.start_writer()
    for k in range(500):                                                # 100 chunks
        log.append(t=float(k), v=np.full(3, k))
    log.close()
    back = read_log(tmp_path, "x")
    assert np.array_equal(back["t"], np.arange(500.0))
    assert np.array_equal(back["v"][:, 2], np.arange(500))
    assert log.rows_written == 500


def test_an_error_on_the_writer_thread_is_raised_by_close(tmp_path):
    log = ChunkedLog(tmp_path, "x", chunk_rows=3)
    (tmp_path / "x.00001.npz").mkdir()           # the second chunk cannot be written
    log.start_writer()
    for k in range(9):
        log.append(t=float(k))                   # appending never raises: the loop goes on
    with pytest.raises(OSError):
        log.close()
    assert (tmp_path / "x.00000.npz").is_file()


@pytest.mark.parametrize("values", [
    [float(k) for k in range(1000)],
    [np.arange(6.0) + k for k in range(1000)],
    list(range(450)) + [0.5] * 10,               # int pieces, then a float piece
    [True] * 300 + [1] * 5,                      # bool pieces, then an int piece
    [np.zeros(3)] * 10,                          # fewer rows than a piece
])
def test_column_array_equals_np_array(values):
    a, b = column_array(values, piece_rows=100), np.array(values)
    assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


def test_column_array_refuses_ragged_rows_as_np_array_does():
    values = [np.zeros(3)] * 150 + [np.zeros(4)] * 150
    with pytest.raises(ValueError):
        np.array(values)
    with pytest.raises(ValueError):
        column_array(values, piece_rows=100)


def test_a_realtime_autopilot_log_is_complete_with_the_writer_thread(tmp_path):
    """Small chunks (many writes while the loop runs): every tick's row is on disk, in
    order, and the loop itself never wrote a chunk (the stall breakdown is in the stats).
    Nothing here is a rate, so it runs beside the other tests (a stall skips deadlines, and
    every tick that ran is still logged)."""
    from auv.hil.launcher import launch
    from tests.test_hil import SC

    over = {"duration": 4.0, "reference": {"t_ramp": 1.0}, "controller": {"rate": 200.0}}
    # the npz chunks are the autopilot's log without its MCAP (--no-mcap)
    rcs = launch(SC, tmp_path, "zenoh", "realtime", over, timeout=90.0, echo=lambda *_: None,
                 extra_autopilot=["--chunk-rows", "50", "--no-mcap"])
    assert rcs["plant"] == 0 and rcs["autopilot"] == 0, (tmp_path / "autopilot.log").read_text()
    ast = json.loads((tmp_path / "autopilot_stats.json").read_text())
    al = read_log(tmp_path, "autopilot")
    ticks = ast["loop"]["ticks"]
    assert ast["log"]["writer_thread"] and ast["log"]["rows_written"] == len(al["t"])
    assert ast["log"]["chunks"] == len(list(tmp_path.glob("autopilot.*.npz"))) >= 10
    assert ticks - 2 <= len(al["t"]) <= ticks    # the last tick or two may be safe/final ticks
    assert np.all(np.diff(al["t"]) > 0)
    st = ast["stalls"]
    assert st["ticks"] == ticks and set(st["gc_pauses"]) == {"gen0", "gen1", "gen2"}
    assert st["runtime_import_ticks"] == 0
