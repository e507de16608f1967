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
