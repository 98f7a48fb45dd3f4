"""Atomic file output: a failed write never leaves a half-written file that looks complete."""

from __future__ import annotations

import os
import stat

import pytest

from servovalve.io import atomic_path, atomic_write


def test_text_bytes_and_callback_are_written(tmp_path):
    atomic_write(tmp_path / "a.md", "# title\n")
    atomic_write(tmp_path / "b.bin", b"\x00\x01")
    atomic_write(tmp_path / "c.csv", lambda p: p.write_text("x,y\n1,2\n"))
    assert (tmp_path / "a.md").read_text() == "# title\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "c.csv").read_text() == "x,y\n1,2\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.md", "b.bin", "c.csv"]


def test_failed_writer_leaves_previous_file_and_no_temporary(tmp_path):
    target = tmp_path / "result.csv"
    target.write_text("old, complete\n")

    def broken(p):
        p.write_text("half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError, match="disk on fire"):
        atomic_write(target, broken)
    assert target.read_text() == "old, complete\n"
    assert [p.name for p in tmp_path.iterdir()] == ["result.csv"]


def test_failed_first_write_creates_nothing(tmp_path):
    with pytest.raises(ZeroDivisionError), atomic_path(tmp_path / "fig.png") as tmp:
        tmp.write_bytes(b"partial")
        1 / 0  # noqa: B018
    assert list(tmp_path.iterdir()) == []


def test_temporary_keeps_the_extension_for_format_sniffing_writers(tmp_path):
    seen = []
    atomic_write(tmp_path / "fig.png", lambda p: (seen.append(p), p.write_bytes(b"x")))
    assert seen[0].suffix == ".png" and seen[0].parent == tmp_path
    assert not seen[0].exists()


def test_result_has_ordinary_permissions(tmp_path):
    mask = os.umask(0o022)
    try:
        atomic_write(tmp_path / "t.txt", "x")
    finally:
        os.umask(mask)
    assert stat.S_IMODE((tmp_path / "t.txt").stat().st_mode) == 0o644


def test_rejects_unknown_content_type(tmp_path):
    with pytest.raises(TypeError, match="content"):
        atomic_write(tmp_path / "x", 3.14)
    assert list(tmp_path.iterdir()) == []
