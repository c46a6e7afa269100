"""fileio: atomic writes. A StreamedFile takes pieces in any order, replaces its target only on
commit, and leaves nothing behind (the old target untouched) when its block fails."""

from __future__ import annotations

import os

import pytest

from envbake.fileio import StreamedFile, write_bytes


def test_pieces_in_any_order_replace_the_target_on_commit(tmp_path):
    target = write_bytes(tmp_path / "out.bin", b"old")
    data = os.urandom(3 * 4096 + 17)
    cuts = [0, 100, 4096, 9000, len(data)]
    with StreamedFile(target) as file:
        for a, b in reversed(list(zip(cuts, cuts[1:]))):
            file.put(a, data[a:b])
            assert target.read_bytes() == b"old"  # untouched until commit
        assert file.holds(0, len(data)) and file.holds(150, 5000)
        assert file.commit() == target
    assert target.read_bytes() == data
    assert oct(target.stat().st_mode & 0o777) == "0o644"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]


def test_holds_needs_every_byte(tmp_path):
    with StreamedFile(tmp_path / "out.bin") as file:
        file.put(10, b"x" * 10)
        file.put(20, b"y" * 5)
        file.put(30, b"z" * 10)
        assert file.holds(10, 15) and file.holds(12, 5) and file.holds(32, 8) and file.holds(0, 0)
        assert not file.holds(10, 21) and not file.holds(5, 10) and not file.holds(24, 7)
    assert not any(tmp_path.iterdir())  # never committed


def test_a_failed_block_leaves_the_old_target_and_no_temporary(tmp_path):
    target = write_bytes(tmp_path / "out.bin", b"old")
    with pytest.raises(RuntimeError):
        with StreamedFile(target) as file:
            file.put(0, b"new half-written")
            raise RuntimeError("the bake failed")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.bin"]
