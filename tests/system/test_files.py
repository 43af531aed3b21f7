"""engage.system.files: atomic writes that leave the target intact on failure, digests,
writability."""

import os
import stat
import subprocess
import sys

import pytest

from engage.system.errors import StorageError
from engage.system.files import (
    atomic_write,
    check_writable,
    file_digest,
    remove_temporaries,
    sha256,
)


def test_atomic_write_replaces_and_digest_matches(tmp_path):
    path = tmp_path / "a.bin"
    atomic_write(path, b"old")
    atomic_write(path, b"new contents")
    assert path.read_bytes() == b"new contents"
    assert file_digest(path) == (12, sha256(b"new contents"))
    assert list(tmp_path.iterdir()) == [path]  # no temporary left


def test_a_new_file_gets_the_umask_permissions_and_a_replaced_one_keeps_its_own(tmp_path):
    mask = os.umask(0o022)
    try:
        atomic_write(tmp_path / "new", b"x")
        assert stat.S_IMODE((tmp_path / "new").stat().st_mode) == 0o644
        (tmp_path / "new").chmod(0o640)
        atomic_write(tmp_path / "new", b"y")
        assert stat.S_IMODE((tmp_path / "new").stat().st_mode) == 0o640
    finally:
        os.umask(mask)


_EFBIG_SCRIPT = """
import resource, sys
from engage.system.files import atomic_write
from engage.system.errors import StorageError
resource.setrlimit(resource.RLIMIT_FSIZE, (1000, 1000))
try:
    atomic_write(sys.argv[1], b"y" * 5000)
except StorageError as err:
    print(err)
"""


def test_a_write_over_the_file_size_limit_names_the_path_and_leaves_the_old_file(tmp_path):
    """RLIMIT_FSIZE makes write() fail with EFBIG (Python ignores SIGXFSZ): as a full disk."""
    path = tmp_path / "log.parquet"
    path.write_bytes(b"old")
    done = subprocess.run(
        [sys.executable, "-c", _EFBIG_SCRIPT, str(path)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == f"{path}: cannot write: File too large (EFBIG)"
    assert path.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.parquet"]


def test_a_missing_folder_is_a_storage_error(tmp_path):
    with pytest.raises(StorageError, match=r"missing/x: cannot write: No such file .*\(ENOENT\)"):
        atomic_write(tmp_path / "missing" / "x", b"x")
    err = StorageError("x")
    assert isinstance(err, OSError)  # callers catching OSError still catch it


def test_remove_temporaries_removes_only_temporaries(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / ".unit.parquet.abc.tmp").write_bytes(b"partial")
    (tmp_path / "s" / "unit.parquet").write_bytes(b"whole")
    removed = remove_temporaries(tmp_path)
    assert [p.name for p in removed] == [".unit.parquet.abc.tmp"]
    assert [p.name for p in (tmp_path / "s").iterdir()] == ["unit.parquet"]


@pytest.mark.parametrize("mode", [0o555, 0o444])
def test_check_writable_refuses_a_path_without_write_bits_even_for_root(tmp_path, mode):
    target = tmp_path / "protected"
    target.mkdir()
    target.chmod(mode)
    try:
        with pytest.raises(
            StorageError, match=rf"protected: the folder is read-only \(mode 0{mode:o}\)"
        ):
            check_writable(target)
    finally:
        target.chmod(0o755)
    check_writable(target)  # writable again
    check_writable(tmp_path / "does-not-exist")  # a missing path is fine


def test_an_append_only_file_grows_by_whole_records_and_takes_back_a_failed_one(
    tmp_path, monkeypatch
):
    import os

    from engage.system.files import AppendOnlyFile

    log = AppendOnlyFile(tmp_path / "events.jsonl")
    log.append(b"one\n")
    log.append(b"two\n")
    real_write = os.write

    def short(fd, data):
        return real_write(fd, data[:2])

    monkeypatch.setattr(os, "write", short)
    with pytest.raises(OSError, match="short write"):
        log.append(b"three\n")
    monkeypatch.setattr(os, "write", real_write)
    log.close()
    assert (tmp_path / "events.jsonl").read_bytes() == b"one\ntwo\n"
    log.append(b"four\n")  # reopens
    log.close()
    assert (tmp_path / "events.jsonl").read_bytes() == b"one\ntwo\nfour\n"


def test_a_prepared_folder_replaces_the_old_one_whole(tmp_path):
    from engage.system.files import replace_folder, truncate_file, write_new_file

    target = tmp_path / "snap"
    target.mkdir()
    (target / "old.txt").write_text("old")
    prepared = tmp_path / ".tmp-snap"
    prepared.mkdir()
    write_new_file(prepared / "meta.json", b"{}")
    replace_folder(prepared, target)
    assert sorted(p.name for p in target.iterdir()) == ["meta.json"] and not prepared.exists()
    truncate_file(target / "meta.json", 1)
    assert (target / "meta.json").read_bytes() == b"{"


def test_json_digest_ignores_key_order():
    from engage.system.files import json_digest, sha256

    assert json_digest({"a": 1, "b": [2]}) == json_digest({"b": [2], "a": 1})
    assert json_digest({"a": 1}) == sha256(b'{"a": 1}')
