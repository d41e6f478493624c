"""The writer (issue 13): which output paths it refuses, how it names and cleans its
temporary files, and what a failed write leaves behind (nothing but the previous bank).

The end-to-end campaign through ``bankc build`` is ``tests/test_writer_faults.py``."""

from __future__ import annotations

import errno
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from stress.common import child_env

from bankc import format as fmt
from bankc.compile import write as write_mod
from bankc.compile.write import (
    STALE_AGE,
    check_output,
    is_bank_file,
    remove_stale_temp_files,
    temp_file_target,
    write_bank,
)
from bankc.errors import BankcError, BankWriteError, ConfigError
from bankc.runtime import load_bank

from helpers.banks import bank_values
from helpers.h5 import read_bank_h5

ROOT_ONLY = pytest.mark.skipif(os.geteuid() != 0, reason="needs root (mknod, mount)")


@pytest.fixture(scope="module")
def vals():
    return bank_values()


@pytest.fixture
def bank(tmp_path, vals):
    """An existing bank ``bank.h5`` (mode 0640) and its bytes."""
    path = write_bank(tmp_path / "bank.h5", vals)
    os.chmod(path, 0o640)
    return path, path.read_bytes()


def _old(path: Path) -> None:
    past = time.time() - STALE_AGE - 5.0
    os.utime(path, (past, past))


# --- temporary names ---------------------------------------------------------------------------

@pytest.mark.parametrize("name, target", [
    (".bank.h5.0a1b2c3d.tmp", "bank.h5"),
    (".bank.h5.x.0a1b2c3d.tmp", "bank.h5.x"),  # another target's, not bank.h5's
    (".*.ab.tmp", "*"),
    (".bank[v2].h5.ab.tmp", "bank[v2].h5"),
    (".a.b.tmp", "a"),
    ("bank.h5.ab.tmp", None),    # no leading dot
    (".bank.h5.tmp", "bank"),    # the temp file of a target named "bank"
    (".bank.h5..tmp", None),     # empty tag
    ("..tmp", None),
    (".tmp", None),
    (".bank.h5.ab.tmpx", None),
])
def test_a_temporary_name_belongs_to_exactly_one_target(name, target):
    assert temp_file_target(name) == target


def test_the_writer_names_its_temporary_file_for_its_target_only(tmp_path, monkeypatch, vals):
    seen = []
    real = write_mod._write_all

    def spy(fd, data):
        seen.append(sorted(p.name for p in tmp_path.iterdir()))
        real(fd, data)

    monkeypatch.setattr(write_mod, "_write_all", spy)
    write_bank(tmp_path / "bank[v2].h5", vals)
    (tmp_name,) = [n for n in seen[0] if n.endswith(".tmp")]
    assert temp_file_target(tmp_name) == "bank[v2].h5"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bank[v2].h5"]


@pytest.mark.parametrize("target", ["*", "bank[v2].h5", "?.h5", "b*.h5", "[!a]*"])
def test_stale_cleanup_takes_names_literally(tmp_path, target):
    """Only the target's own old leftovers go, whatever pattern characters its name holds."""
    own = [f".{target}.0a1b2c3d.tmp", f".{target}.young.tmp"]
    others = [".bankv.h5.0a1b2c3d.tmp", ".bank2.h5.0a1b2c3d.tmp", ".b1.h5.0a1b2c3d.tmp",
              ".x.h5.0a1b2c3d.tmp", f".{target}.x.0a1b2c3d.tmp", "a.txt", "b.h5", "c.dat", "d", "e.toml",
              "f.tmp"]
    for name in own + others:
        (tmp_path / name).write_bytes(b"partial")
        if "young" not in name:
            _old(tmp_path / name)
    removed = remove_stale_temp_files(tmp_path / target)
    assert [p.name for p in removed] == [own[0]]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(own[1:] + others)


def test_stale_cleanup_leaves_links_and_folders_named_like_leftovers(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("keep")
    (tmp_path / ".bank.h5.aa.tmp").symlink_to(victim)
    (tmp_path / ".bank.h5.bb.tmp").mkdir()
    for p in (tmp_path / ".bank.h5.aa.tmp", tmp_path / ".bank.h5.bb.tmp"):
        past = time.time() - STALE_AGE - 5.0
        os.utime(p, (past, past), follow_symlinks=False)
    assert remove_stale_temp_files(tmp_path / "bank.h5") == []
    assert victim.read_text() == "keep" and (tmp_path / ".bank.h5.bb.tmp").is_dir()


# --- output paths --------------------------------------------------------------------------------

def _refused(path, match, **kw):
    with pytest.raises(ConfigError, match=match) as info:
        check_output(path, **kw)
    assert info.value.path == "output" and repr(os.fspath(path)) in info.value.message
    return info.value


def test_refused_outputs_name_the_path_and_the_reason(tmp_path, bank):
    (tmp_path / "d").mkdir()
    (tmp_path / "notes.txt").write_text("notes")
    os.mkfifo(tmp_path / "fifo")
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[vehicle]\n")
    os.link(cfg, tmp_path / "hard.toml")
    (tmp_path / "link.h5").symlink_to(tmp_path / "notes.txt")
    (tmp_path / "dangling.h5").symlink_to(tmp_path / "nothing.h5")
    t = str(tmp_path)
    _refused("", "the path is empty")
    _refused(f"{t}/d", "it is a directory")
    _refused(f"{t}/d", "it is a directory", force=True)
    _refused(f"{t}/new/", "names a folder")
    _refused(f"{t}/.", "it is a directory")  # pathlib drops a trailing "/."
    _refused(f"{t}/d/..", "names a folder")
    _refused(f"{t}/fifo", "FIFO", force=True)
    _refused(f"{t}/missing/b.h5", "does not exist")
    _refused(f"{t}/notes.txt/b.h5", "is not a folder")
    _refused(f"{t}/notes.txt", "not a bankc bank; --force")
    _refused(f"{t}/link.h5", "symbolic link")
    _refused(f"{t}/dangling.h5", "symbolic link")
    _refused(f"{t}/{'n' * 250}", "too long")
    _refused(f"{t}/.bank.h5.0a1b2c3d.tmp", "temporary files")
    _refused(f"{t}/b\x00.h5", "NUL")
    for spelling in (cfg, f"{t}/d/../cfg.toml", tmp_path / "hard.toml"):
        _refused(spelling, "input config", inputs=[cfg], force=True)


def test_accepted_outputs(tmp_path, bank):
    (tmp_path / "empty.h5").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("notes")
    (tmp_path / "link.h5").symlink_to(tmp_path / "notes.txt")
    path, _ = bank
    for p in (tmp_path / "new.h5", path, tmp_path / "empty.h5", tmp_path / "*", tmp_path / "bank[v2].h5"):
        assert check_output(p) == Path(p)
    assert check_output(tmp_path / "notes.txt", force=True) == tmp_path / "notes.txt"
    assert check_output(tmp_path / "link.h5", force=True) == tmp_path / "link.h5"
    assert check_output(tmp_path / "new.h5", inputs=["<string>", tmp_path / "nothing.toml"])


@ROOT_ONLY
def test_a_device_is_refused_even_with_force(tmp_path):
    dev = tmp_path / "null"  # a copy of /dev/null: the real one is never the test's target
    os.mknod(dev, 0o666 | stat.S_IFCHR, os.makedev(1, 3))
    _refused(dev, "character device", force=True)
    assert stat.S_ISCHR(os.lstat(dev).st_mode)


def _readonly(folder: Path):
    """Make ``folder`` read-only for this process (a bind mount as root); returns an undo."""
    if os.geteuid() != 0:
        os.chmod(folder, 0o555)
        return lambda: os.chmod(folder, 0o755)
    res = subprocess.run(["mount", "--bind", "-o", "ro", str(folder), str(folder)], capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount read-only: {res.stderr.decode()}")
    return lambda: subprocess.run(["umount", str(folder)], check=True)


def test_a_read_only_folder_is_refused(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    undo = _readonly(ro)
    try:
        _refused(ro / "b.h5", "not writable")
    finally:
        undo()


def test_a_fifo_is_never_opened(tmp_path):
    """Opening a FIFO for reading blocks until a writer comes: the checks must not."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)

    def hang(signum, frame):
        raise TimeoutError("blocked on the FIFO")

    old = signal.signal(signal.SIGALRM, hang)
    signal.alarm(10)
    try:
        assert not is_bank_file(fifo)
        _refused(fifo, "FIFO")
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def test_a_bank_is_recognized_by_its_bytes(tmp_path, bank, vals):
    path, data = bank
    assert is_bank_file(path)
    (tmp_path / "other.h5").write_bytes(data.replace(fmt.FORMAT_NAME.encode(), b"other-bank"))
    (tmp_path / "cut.h5").write_bytes(data[:4096])  # a damaged bank is still a bank
    (tmp_path / "text.h5").write_bytes(b"bankc-bank" * 10)
    assert not is_bank_file(tmp_path / "other.h5") and is_bank_file(tmp_path / "cut.h5")
    assert not is_bank_file(tmp_path / "text.h5") and not is_bank_file(tmp_path / "none.h5")


# --- writing -------------------------------------------------------------------------------------

def test_written_bank_holds_every_value_and_the_recomputed_digest(tmp_path, vals, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the in-memory HDF5 file must not appear here
    out = tmp_path / "out"
    out.mkdir()
    write_bank(out / "b.h5", vals)
    assert sorted(os.listdir(tmp_path)) == ["out"] and os.listdir(out) == ["b.h5"]
    read, root = read_bank_h5(out / "b.h5")  # plain h5py, not bankc's reader
    assert root[fmt.ATTR_DIGEST] == fmt.canonical_digest(vals)
    for key in ("/controllers/H", "/gap/matrix", "/models/A"):
        np.testing.assert_array_equal(read[key], vals[key])
    assert load_bank(out / "b.h5").content_digest == fmt.canonical_digest(vals)


def test_a_new_bank_gets_the_umask_mode_and_a_replaced_one_keeps_its_mode(tmp_path, bank, vals):
    path, _ = bank
    os.chmod(path, 0o604)
    write_bank(path, vals)
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o604
    old = os.umask(0o027)
    try:
        write_bank(tmp_path / "new.h5", vals)
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "new.h5").st_mode) == 0o640


def test_force_replaces_a_symlink_never_the_file_it_points_to(tmp_path, vals):
    victim = tmp_path / "victim.txt"
    victim.write_text("not a bank")
    link = tmp_path / "link.h5"
    link.symlink_to(victim)
    with pytest.raises(ConfigError, match="symbolic link"):
        write_bank(link, vals)
    write_bank(link, vals, force=True)
    assert victim.read_text() == "not a bank"
    assert stat.S_ISREG(os.lstat(link).st_mode) and load_bank(link).n_controllers >= 1


def _fail_writes(monkeypatch, err):
    """The first write to a regular file is cut short, the next raises ``err``."""
    real, cut = os.write, set()

    def write(fd, data):
        if stat.S_ISREG(os.fstat(fd).st_mode):
            if fd in cut:
                raise OSError(err, os.strerror(err))
            cut.add(fd)
            return real(fd, bytes(data)[: len(data) // 2])
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EFBIG, errno.EIO, errno.EDQUOT])
def test_a_failed_write_leaves_the_previous_bank_and_no_temp_file(tmp_path, bank, vals, monkeypatch, err):
    path, before = bank
    _fail_writes(monkeypatch, err)
    with pytest.raises(BankWriteError) as info:
        write_bank(path, vals)
    monkeypatch.undo()
    e = info.value
    assert isinstance(e, OSError) and isinstance(e, BankcError)
    assert e.errno == err and e.filename == str(path) and e.strerror == os.strerror(err)
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["bank.h5"]


def test_a_failed_fsync_leaves_the_previous_bank_and_no_temp_file(tmp_path, bank, vals, monkeypatch):
    path, before = bank

    def fsync(fd):
        raise OSError(errno.EIO, os.strerror(errno.EIO))

    monkeypatch.setattr(os, "fsync", fsync)
    with pytest.raises(BankWriteError, match="Input/output error"):
        write_bank(path, vals)
    monkeypatch.undo()
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["bank.h5"]


def test_a_target_replaced_by_a_fifo_during_the_write_is_not_replaced(tmp_path, vals, monkeypatch):
    """The target is checked again just before ``os.replace``."""
    target = tmp_path / "b.h5"
    real = write_mod._write_all

    def swap(fd, data):
        os.mkfifo(target)
        real(fd, data)

    monkeypatch.setattr(write_mod, "_write_all", swap)
    with pytest.raises(ConfigError, match="FIFO"):
        write_bank(target, vals)
    assert stat.S_ISFIFO(os.lstat(target).st_mode) and os.listdir(tmp_path) == ["b.h5"]


WRITE_UNDER_LIMIT = r"""
import resource, sys
from bankc.compile.write import write_bank
from bankc.errors import BankWriteError
from helpers.banks import bank_values
vals = bank_values()
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[2]), int(sys.argv[2])))
try:
    write_bank(sys.argv[1], vals)
except BankWriteError as exc:
    print("BankWriteError", exc.errno)
"""


def test_a_file_size_limit_is_a_clean_error(tmp_path, bank):
    """RLIMIT_FSIZE below the bank's size: EFBIG (Python ignores SIGXFSZ), in a real process."""
    path, before = bank
    res = subprocess.run([sys.executable, "-c", WRITE_UNDER_LIMIT, str(path), str(len(before) // 3)],
                         env=child_env(), capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split() == ["BankWriteError", str(errno.EFBIG)]
    assert path.read_bytes() == before and os.listdir(tmp_path) == ["bank.h5"]


@ROOT_ONLY
def test_a_full_disk_is_a_clean_error(tmp_path, vals):
    full = tmp_path / "full"
    full.mkdir()
    data = write_bank(tmp_path / "b.h5", vals).read_bytes()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={len(data) + 16384}", "tmpfs", str(full)],
                         capture_output=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {res.stderr.decode()}")
    try:
        (full / "b.h5").write_bytes(data)
        with pytest.raises(BankWriteError) as info:
            write_bank(full / "b.h5", vals)
        assert info.value.errno == errno.ENOSPC
        assert (full / "b.h5").read_bytes() == data and os.listdir(full) == ["b.h5"]
    finally:
        subprocess.run(["umount", str(full)], check=True)
