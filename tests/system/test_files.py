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
