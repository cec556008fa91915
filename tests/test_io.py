"""Atomic writes: complete or absent, with the permissions a plain open gives, and no temporary files
left forever by a killed writer."""
import os
import time

import pytest

from spa_lite.utils.io import STALE_TMP_SECONDS, atomic_path, atomic_write_text


def test_atomic_writes_respect_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644  # readable by collaborators
        os.umask(0o077)
        atomic_write_text(tmp_path / "b.txt", "y")
        assert (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o600
    finally:
        os.umask(old)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "r.json"
    atomic_write_text(target, "old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_temporaries_of_a_killed_writer_are_cleaned_on_the_next_write(tmp_path):
    target = tmp_path / "c.pt"
    stale, fresh = tmp_path / ".c.pt.abc123.tmp", tmp_path / ".c.pt.def456.tmp"
    stale.write_text("left by a kill"), fresh.write_text("another writer, now")
    day_ago = time.time() - STALE_TMP_SECONDS - 60
    os.utime(stale, (day_ago, day_ago))
    atomic_write_text(target, "new")
    assert not stale.exists() and fresh.exists() and target.read_text() == "new"


def test_torch_saves_of_the_same_tensors_are_the_same_bytes(tmp_path):
    import hashlib

    import torch

    from spa_lite.utils.io import atomic_torch_save

    obj = {"w": torch.arange(6, dtype=torch.float16).reshape(2, 3), "meta": {"format": "x"}}
    atomic_torch_save(obj, tmp_path / "a.pt")
    atomic_torch_save(obj, tmp_path / "b.pt")  # another name, another temporary file
    digest = [hashlib.sha256((tmp_path / n).read_bytes()).hexdigest() for n in ("a.pt", "b.pt")]
    assert digest[0] == digest[1]
    assert torch.equal(torch.load(tmp_path / "a.pt")["w"], obj["w"])
