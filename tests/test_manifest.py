"""Run manifests: typed reading, schema versions, atomic writes with the user's umask, locks."""

from __future__ import annotations

import json
import os
import stat

import pytest

from calib.errors import DataError
from calib.manifest import SCHEMA, DirLock, Manifest, atomic_write_text, read_manifest, sha256_file, write_manifest


def test_written_manifest_reads_back_typed(tmp_path):
    write_manifest(tmp_path, "model", settings={"kind": "pca"}, problem={"spec": {"name": "rosenbrock"},
                   "theta_space": [{"name": "A", "lower": 1.0, "upper": 2.0}]}, inputs={"dataset_dir": "/d"})
    m = read_manifest(tmp_path, "model")
    assert isinstance(m, Manifest) and m.kind == "model" and m.schema == SCHEMA
    assert m.spec == {"name": "rosenbrock"} and m.dataset_dir == "/d" and m.settings == {"kind": "pca"}
    assert m.space("theta").names == ["A"] and m.space("x") is None
    with pytest.raises(DataError, match="holds a 'model' run, expected a 'dataset' run"):
        read_manifest(tmp_path, "dataset")


def test_schema_1_is_read_and_a_newer_schema_is_refused(tmp_path):
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "model", "inputs": {"dataset": "/old"}}))
    old = read_manifest(tmp_path)
    assert old.schema == 1 and old.dataset_dir == "/old"  # models of calib 0.1 named it inputs.dataset
    (tmp_path / "manifest.json").write_text(json.dumps({"kind": "model", "schema": SCHEMA + 1}))
    with pytest.raises(DataError, match="written by a newer calib"):
        read_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text("[1, 2]")
    with pytest.raises(DataError, match="not a calib manifest"):
        read_manifest(tmp_path)


def test_files_follow_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.txt", "hello")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.txt").stat().st_mode) == 0o644
    assert sha256_file(tmp_path / "a.txt") == "2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824"
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_locked_directory_refuses_a_second_writer(tmp_path):
    with DirLock(tmp_path, "validation"):
        with pytest.raises(DataError, match=f"another validation \\(process {os.getpid()}\\) is writing"):
            DirLock(tmp_path, "validation").acquire()
    DirLock(tmp_path).acquire().release()  # released on exit
