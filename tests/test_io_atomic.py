"""Atomic output: nothing left on failure, usual file permissions on success."""

from __future__ import annotations

import os

import pytest

from vnla_tools.io.atomic import atomic_outputs, write_json, write_text


def test_permissions_follow_umask(tmp_path):
    old = os.umask(0o022)
    try:
        write_text(tmp_path / "a.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o644


def test_failure_leaves_nothing(tmp_path):
    (tmp_path / "keep.json").write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_outputs([tmp_path / "keep.json", tmp_path / "new.json"]) as (a, b):
            a.write_text("new")
            b.write_text("new")
            raise RuntimeError("crash")
    assert (tmp_path / "keep.json").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.json"]
    write_json(tmp_path / "keep.json", {"b": 1, "a": [1]})
    assert (tmp_path / "keep.json").read_text() == '{\n    "a": [\n        1\n    ],\n    "b": 1\n}\n'
