"""sim.cache: the one "hash → temp file → os.replace" helper (object decompositions, reduced hulls, pictures)."""

from __future__ import annotations

import stat

import pytest

from sim.cache import content_key, write_atomic


def test_content_key_is_the_sha256_prefix_of_all_parts():
    assert content_key(b"ab", b"c") == content_key(b"abc")
    assert content_key(b"abc") == "ba7816bf8f01cfea414140de5dae2223"  # SHA-256("abc"), first 32 hex digits
    assert len(content_key(b"x", length=12)) == 12


def test_write_atomic_replaces_the_file_and_sets_the_mode(tmp_path):
    target = tmp_path / "a" / "b" / "entry.npz"
    write_atomic(target, lambda f: f.write(b"one"))
    write_atomic(target, lambda f: f.write(b"two"), mode=0o644)
    assert target.read_bytes() == b"two"
    assert stat.S_IMODE(target.stat().st_mode) == 0o644
    assert sorted(p.name for p in target.parent.iterdir()) == ["entry.npz"]  # no temp file left


def test_a_failed_write_leaves_neither_a_temp_file_nor_a_partial_target(tmp_path):
    target = tmp_path / "entry.glb"
    write_atomic(target, lambda f: f.write(b"old"))

    def half(f):
        f.write(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(target, half)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["entry.glb"]
