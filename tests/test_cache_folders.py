"""Compiled kernels are kept per source hash in ~/.cache/pherocom; superseded ones are pruned."""

import os
import time

import pherocom


def _aged(folder, days):
    t = time.time() - days * 86400
    os.utime(folder, (t, t))


def test_a_new_folder_prunes_its_kind_past_the_recent_ones(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    base = tmp_path / "pherocom"
    for i in range(7):  # numba-0 the oldest (30 days), numba-6 the most recent (6 days)
        (base / f"numba-{i}").mkdir(parents=True)
        (base / f"numba-{i}" / "k.nbi").write_bytes(b"x")
        _aged(base / f"numba-{i}", 30 - 4 * i)
    (base / "aot-old").mkdir()
    _aged(base / "aot-old", 60)
    (base / "notes").mkdir()
    _aged(base / "notes", 60)

    got = pherocom.cache_folder("numba-new")
    assert got == base / "numba-new" and got.is_dir()
    left = sorted(p.name for p in base.iterdir())
    # the new one and the 3 next most recent stay (4 kept), and numba-3 (18 days) goes with the older;
    # another kind (aot-) and foreign folders are not touched
    assert left == ["aot-old", "notes", "numba-4", "numba-5", "numba-6", "numba-new"], left


def test_recently_used_folders_stay_however_many_there_are(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    base = tmp_path / "pherocom"
    for i in range(10):  # another checkout may be loading kernels from any of these now
        (base / f"numba-{i}").mkdir(parents=True)
        _aged(base / f"numba-{i}", 1)
    pherocom.cache_folder("numba-new")
    assert len(list(base.iterdir())) == 11


def test_using_a_folder_again_marks_it_recent_and_prunes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    base = tmp_path / "pherocom"
    for i in range(6):
        (base / f"numba-{i}").mkdir(parents=True)
        _aged(base / f"numba-{i}", 10 + i)
    assert pherocom.cache_folder("numba-5") == base / "numba-5"  # the oldest, in use again
    assert len(list(base.iterdir())) == 6  # not a new folder: no pruning
    assert time.time() - (base / "numba-5").stat().st_mtime < 60
    pherocom.cache_folder("numba-new")  # numba-5 is now the most recent old one: 2, 3, 4 (12-14 days) go
    assert sorted(p.name for p in base.iterdir()) == ["numba-0", "numba-1", "numba-5", "numba-new"]
