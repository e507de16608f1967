"""Atomic writes: fsynced before the rename, except inside ``scratch()``."""

from __future__ import annotations

import os

import pytest

from armservo.sim import files


def test_scratch_skips_fsync_only_inside_its_block(tmp_path, monkeypatch) -> None:
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real(fd)))
    files.atomic_write(tmp_path / "a.json", b"1")
    assert len(synced) == 1
    with pytest.raises(RuntimeError), files.scratch():
        files.atomic_write(tmp_path / "b.json", b"2")
        assert len(synced) == 1
        raise RuntimeError("the block fails")
    files.atomic_write(tmp_path / "c.json", b"3")  # durable again after a failed block
    assert len(synced) == 2
    assert [(tmp_path / n).read_bytes() for n in ("a.json", "b.json", "c.json")] == \
        [b"1", b"2", b"3"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.json", "c.json"]


def test_a_scratch_runs_chunks_stay_in_memory_up_to_the_limit(tmp_path, monkeypatch) -> None:
    """Inside scratch() the signal chunks are kept (copies: the log reuses its buffer)
    and no chunk file is written; beyond the limit they all go to disk, in order; outside
    it every chunk is a file, as load_signals reads them."""
    import numpy as np

    from armservo.sim import signals
    from armservo.sim.signals import ChunkWriter, load_signals

    cols = {"t": (0, ()), "x": (1, (2,))}
    buf = np.zeros((4, 3))

    def fill(writer, chunks):
        for k in range(chunks):
            buf[:] = k + np.arange(12.0).reshape(4, 3)
            writer.write(buf[:3], 3 * k)  # a view of the reused buffer

    want = [k + np.arange(12.0).reshape(4, 3)[:3] for k in range(3)]
    with files.scratch():
        w = ChunkWriter(tmp_path / "mem", cols, 3)
        fill(w, 3)
    assert [p.name for p in (tmp_path / "mem").iterdir()] == ["chunk_columns.json"]
    assert w.rows == 9 and w.chunks == 3
    assert all(np.array_equal(a, b) for a, b in zip(w.written(), want, strict=True))
    monkeypatch.setattr(signals, "MEMORY_LIMIT", 2 * buf[:3].nbytes)
    with files.scratch():
        w = ChunkWriter(tmp_path / "spill", cols, 3)
        fill(w, 3)
    assert sorted(p.name for p in (tmp_path / "spill").glob("chunk_0*.npy")) == \
        ["chunk_000000.npy", "chunk_000001.npy", "chunk_000002.npy"]
    assert all(np.array_equal(a, b) for a, b in zip(w.written(), want, strict=True))
    w = ChunkWriter(tmp_path / "disk", cols, 3)
    fill(w, 3)
    got = load_signals(tmp_path / "disk")
    assert np.array_equal(got["t"], np.concatenate(want)[:, 0])
    assert all(np.array_equal(a, b) for a, b in zip(w.written(), want, strict=True))
