"""Stage 7: write the bank, following ``bankc.format`` exactly, atomically.

The output path is checked before a build computes anything (:func:`check_output`): the
folder must exist and be writable, and the target must be absent, a bank, or an empty
regular file. Refused always: a directory, a device, a FIFO, a socket, the build's input
config, an empty path, a name of the writer's temporary-file form. Refused unless
``force``: a regular file that is not a bankc bank, and a symbolic link (with ``force``
the link itself is replaced by the bank; the file it points to is never opened for
writing).

Atomic replacement: the HDF5 file is built in memory (h5py's core driver, no backing
store), then its bytes are written with ``os.write`` to a temporary file in the target
folder, fsync'ed, moved over the target with ``os.replace``, and the folder fsync'ed. A
failure at any point (a full disk, a file-size limit, an I/O error) raises ``OSError``,
removes the temporary file and leaves the previous bank untouched; so does a Ctrl-C that
comes before the replacement (SIGINT is held while the file is written and taken just
before ``os.replace``). A replaced bank keeps its permission bits.

A writer killed outright (SIGKILL, power loss) cannot remove its temporary file
``.NAME.TAG.tmp`` (TAG: 8 hex digits, never a dot, so a temporary name belongs to exactly
one target name); it never has the target's name and nothing reads it. Every writer
holds a shared ``flock`` on the target folder while it writes, so the next writer that
gets the folder's lock exclusively knows no other writer of that folder is alive and
removes the leftovers of its own target (those unchanged for :data:`STALE_AGE` seconds, a
margin for file systems whose locks do not reach other hosts). Names are compared as
strings, never as patterns.
"""

from __future__ import annotations

import itertools
import os
import secrets
import stat
import time
from pathlib import Path

import numpy as np

from bankc import format as fmt
from bankc.errors import BankcValueError, BankWriteError, ConfigError
from bankc.interrupts import held_interrupts

__all__ = ["write_bank", "write_image", "bank_values", "check_output", "is_bank_file", "temp_file_target",
           "remove_stale_temp_files", "STALE_AGE"]

#: Seconds a temporary file must have been left unchanged before it may count as a leftover.
STALE_AGE = 60.0
#: Bytes of an existing file read to tell whether it is a bank (:func:`is_bank_file`).
SNIFF_BYTES = 64 * 1024
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_TAG_HEX = 4  # random bytes of a temporary name's TAG (8 hex digits)
_image_names = itertools.count()
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_CLOEXEC", 0)

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no folder lock, leftovers stay
    fcntl = None


def _lock_folder(folder: Path, how: str):
    """An fd of ``folder`` holding a ``"shared"`` or ``"exclusive"`` flock, or None (held
    elsewhere, or no flock here). Never waits."""
    if fcntl is None:
        return None
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, (fcntl.LOCK_SH if how == "shared" else fcntl.LOCK_EX) | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _folder(target: Path) -> Path:
    return target.parent if str(target.parent) else Path(".")


def temp_file_target(name: str) -> str | None:
    """The target name whose temporary file ``name`` is (``.NAME.TAG.tmp``, TAG without a
    dot), or None when ``name`` is no writer's temporary file."""
    if not (name.startswith(".") and name.endswith(".tmp")):
        return None
    target, dot, tag = name[1:-4].rpartition(".")
    return target if dot and target and tag else None


def remove_stale_temp_files(target) -> list[Path]:
    """Remove the temporary files that dead writers left next to ``target``.

    Only when no writer of the folder is alive (its exclusive flock is free), and only the
    regular files ``.NAME.TAG.tmp`` of this target (:func:`temp_file_target`) unchanged for
    :data:`STALE_AGE` seconds.

    Returns
    -------
    list of Path
        The files removed.
    """
    target = Path(target)
    folder = _folder(target)
    fd = _lock_folder(folder, "exclusive")
    if fd is None:
        return []
    removed = []
    try:
        with os.scandir(folder) as entries:
            mine = [e for e in entries if temp_file_target(e.name) == target.name]
        for e in mine:
            try:
                st = e.stat(follow_symlinks=False)
                if stat.S_ISREG(st.st_mode) and time.time() - st.st_mtime >= STALE_AGE:
                    os.unlink(folder / e.name)
                    removed.append(folder / e.name)
            except OSError:
                pass
    finally:
        os.close(fd)
    return removed


def bank_values(*, config, envelope, models, gaps, reduction, controllers, provenance) -> dict:
    """Map every layout path to its value (the writer's side of the contract).

    Parameters
    ----------
    config : BuildConfig
    envelope : Envelope
    models : LinearModels
    gaps : GapMatrix
    reduction : Reduction
    controllers : Controllers
    provenance : dict
        ``bankc_version``, ``numpy_version``, ``h5py_version``, ``hdf5_version``, ``created_utc``.
    """
    import hashlib

    toml = config.to_toml()
    vals = {
        "/provenance@config_sha256": hashlib.sha256(toml.encode("utf-8")).hexdigest(),
        "/provenance/config_toml": toml,
        **_from_fields(config.vehicle, "/vehicle"),  # the layout's fields are VehicleConfig's
        "/envelope/operating_points": envelope.operating_points,
        "/envelope@kind": envelope.kind,
        "/envelope/roll_values": envelope.roll_values,
        "/envelope/pitch_values": envelope.pitch_values,
        "/envelope@roll_periodic": bool(envelope.roll_periodic),
        "/models/sample_time": models.sample_time,
        "/models/A": models.A,
        "/models/B": models.B,
        "/models/A_continuous": models.A_continuous,
        "/models/B_continuous": models.B_continuous,
        "/gap/matrix": gaps.matrix,
        "/gap/peak_frequency": gaps.peak_frequency,
        "/gap@metric": gaps.metric,
        "/gap@solver": gaps.solver,
        "/gap@threshold": reduction.threshold,
        "/reduction/representatives": reduction.representative_points,
        "/reduction/assignment": reduction.assignment,
        "/reduction/coverage_radius": reduction.coverage_radius,
        "/reduction@method": reduction.method,
        # and Controllers'; every 1.2 bank's input rows are the rotor rows of /vehicle
        **_from_fields(controllers, "/controllers", skip=("input_limits",)),
        "/controllers@input_limits": "rotor",
        "/switching@lam": config.switching.lam,
        "/switching@mode": config.switching.mode,
        "/switching/hysteresis": float(np.deg2rad(config.switching.hysteresis_deg)),
    }
    if controllers.move_blocks is None:  # optional (1.3): absent means every move free
        del vals["/controllers/move_blocks"]
    if config.vehicle.rotor_positions is None:  # optional: absent means the "+" rotors of eq. 3
        del vals["/vehicle/rotor_positions"], vals["/vehicle/rotor_moment_ratios"]
    if reduction.n_scenarios > 1:
        vals["/envelope/scenarios"] = config.uncertainty.scenarios()
        vals["/reduction/representative_models"] = reduction.representatives
        vals["/reduction/worst_case_gap"] = reduction.worst_case_gap
    if gaps.computed is not None:
        vals["/gap/computed"] = gaps.computed
        vals["/gap/pivots"] = gaps.pivots
    for key, value in provenance.items():
        vals[f"/provenance@{key}"] = value
    missing = [it.path for it in fmt.LAYOUT if it.required and it.path not in vals]
    if missing:
        raise BankcValueError(f"bank is missing required elements: {missing}")
    return vals


def _from_fields(obj, group: str, skip=()) -> dict:
    """Layout path -> ``getattr(obj, item.field)`` for every item of ``group`` (its datasets
    and attributes) that carries a field, except those named in ``skip``."""
    def in_group(path):
        where = fmt.split_path(path)[0]
        return where == group or where.startswith(group + "/")

    return {it.path: getattr(obj, it.field) for it in fmt.LAYOUT
            if it.field and it.field not in skip and in_group(it.path)}


def _coerce(item: fmt.Item, value):
    if item.kind == "str":
        return str(value)
    if item.kind == "bool":
        return np.asarray(value, dtype=bool)
    dtype = {"f8": "<f8", "i8": "<i8"}[item.kind]
    return np.asarray(value, dtype=dtype)


def _fill(f, vals: dict) -> None:
    """Write every layout element of ``vals`` into the open HDF5 file ``f``."""
    import h5py

    f.attrs[fmt.ATTR_FORMAT] = fmt.FORMAT_NAME  # first: it lands near the start (is_bank_file)
    f.attrs[fmt.ATTR_VERSION] = fmt.FORMAT_VERSION
    f.attrs[fmt.ATTR_DIGEST_ALGO] = fmt.DIGEST_ALGO
    items = fmt.digest_items(vals)
    f.attrs[fmt.ATTR_DIGEST_ITEMS] = np.array(items, dtype=h5py.string_dtype("utf-8"))
    f.attrs[fmt.ATTR_DIGEST] = fmt.canonical_digest(vals, items)
    # datasets first, so attributes can hang on groups and datasets
    for item in fmt.LAYOUT:
        if item.is_attr or item.path not in vals:
            continue
        data = _coerce(item, vals[item.path])
        if item.kind == "str":
            ds = f.create_dataset(item.path, data=data, dtype=h5py.string_dtype("utf-8"))
        elif data.ndim == 0 or data.size == 0:
            ds = f.create_dataset(item.path, data=data)
        else:
            ds = f.create_dataset(item.path, data=data, chunks=data.shape, fletcher32=True)
        ds.attrs["units"] = item.units
        ds.attrs["doc"] = item.doc
    for item in fmt.LAYOUT:
        if not item.is_attr or item.path not in vals:
            continue
        obj, attr = fmt.split_path(item.path)
        grp = f.require_group(obj) if obj != "/" else f
        grp.attrs[attr] = _coerce(item, vals[item.path])


def _bank_image(vals: dict) -> bytes:
    """The bytes of the bank file, built in memory (h5py core driver, no backing store).

    Nothing touches the disk here; the name only identifies the in-memory file to HDF5,
    which refuses two open files of one name."""
    import h5py

    name = f"bankc-image-{os.getpid()}-{next(_image_names)}-{secrets.token_hex(4)}"
    with h5py.File(name, "w", driver="core", backing_store=False, libver=("v108", "latest"),
                   track_order=True) as f:
        _fill(f, vals)
        f.flush()
        return f.id.get_file_image()


# ----------------------------------------------------------------------------- output path


def _refuse(path, why: str):
    raise ConfigError("output", f"cannot write the bank to {os.fspath(path)!r}: {why}")


def is_bank_file(path) -> bool:
    """Whether the regular file ``path`` holds a bankc bank: the HDF5 signature at byte 0 and
    the format name (:data:`bankc.format.FORMAT_NAME`) in its first :data:`SNIFF_BYTES`.

    Bytes only, no HDF5 library: a damaged bank still counts as one (the next build may
    replace it), an unreadable file does not. Never follows a symbolic link, never blocks
    on a FIFO."""
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | _NOFOLLOW)
    except OSError:
        return False
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            return False
        head = os.read(fd, SNIFF_BYTES)
    except OSError:
        return False
    finally:
        os.close(fd)
    return head.startswith(_HDF5_SIGNATURE) and fmt.FORMAT_NAME.encode() in head


def _check_folder(path, target: Path) -> None:
    folder = _folder(target)
    try:
        st = os.stat(folder)
    except FileNotFoundError:
        _refuse(path, f"the folder {os.fspath(folder)!r} does not exist")
    except OSError as exc:
        _refuse(path, f"the folder {os.fspath(folder)!r} cannot be reached ({exc.strerror})")
    if not stat.S_ISDIR(st.st_mode):
        _refuse(path, f"{os.fspath(folder)!r} is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):  # access(2) also reports a read-only mount
        _refuse(path, f"the folder {os.fspath(folder)!r} is not writable")
    try:
        name_max = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError):
        name_max = 255
    longest = len(os.fsencode(f".{target.name}.{'0' * 2 * _TAG_HEX}.tmp"))
    if longest > name_max:
        _refuse(path, f"the name is too long for the temporary file next to it "
                f"({longest} > {name_max} bytes)")


def _check_target(path, target: Path, inputs, force: bool) -> None:
    try:
        st = os.lstat(target)
    except FileNotFoundError:
        return
    kind = st.st_mode
    if stat.S_ISLNK(kind):
        if not force:
            _refuse(path, f"it is a symbolic link (to {os.readlink(target)!r}); the bank would replace "
                    "the link, not the file it points to: give that file's path, or --force to "
                    "replace the link")
        return
    others = {stat.S_IFDIR: "a directory", stat.S_IFCHR: "a character device",
              stat.S_IFBLK: "a block device", stat.S_IFIFO: "a FIFO (named pipe)",
              stat.S_IFSOCK: "a socket"}
    if not stat.S_ISREG(kind):
        _refuse(path, f"it is {others.get(stat.S_IFMT(kind), 'not a regular file')}")
    for src in inputs:
        try:
            s = os.stat(src)
        except (OSError, ValueError, TypeError):
            continue
        if (s.st_dev, s.st_ino) == (st.st_dev, st.st_ino):
            _refuse(path, "it is the build's input config")
    if st.st_size and not force and not is_bank_file(target):
        _refuse(path, "it exists and is not a bankc bank; --force replaces it")


def check_output(path, *, inputs=(), force: bool = False) -> Path:
    """Check that a bank may be written to ``path``, before any work; return it as a Path.

    Parameters
    ----------
    path : str or os.PathLike
        The output file.
    inputs : iterable of path
        Files the build reads (its config): the output must not be one of them.
    force : bool
        Also replace a regular file that is not a bank, and a symbolic link (the link
        itself; the file it points to is never written).

    Raises
    ------
    ConfigError
        Field ``"output"``; the message names the path and the reason (see the module
        docstring for what is refused).
    """
    raw = os.fspath(path)
    if isinstance(raw, bytes):
        raw = os.fsdecode(raw)
    if raw == "":
        _refuse(raw, "the path is empty")
    if "\x00" in raw:
        _refuse(raw, "the path holds a NUL character")
    target = Path(raw)
    if raw.endswith(("/", os.sep)) or target.name in ("", ".", ".."):
        _refuse(raw, "it names a folder, not a file")
    if temp_file_target(target.name) is not None:
        _refuse(raw, "names of the form .NAME.TAG.tmp are reserved for the writer's temporary files")
    _check_folder(raw, target)
    _check_target(raw, target, tuple(inputs), force)
    return target


# ----------------------------------------------------------------------------- writing


def _new_mode(target: Path) -> int:
    """Permission bits of the new file: the replaced bank's, else 0666 less the umask."""
    try:
        st = os.lstat(target)
        if stat.S_ISREG(st.st_mode):
            return stat.S_IMODE(st.st_mode)
    except OSError:
        pass
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _create_temp(folder: Path, name: str) -> tuple[int, Path]:
    """Create ``folder/.NAME.TAG.tmp`` exclusively (0600 until chmod), open for writing."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _NOFOLLOW
    for _ in range(100):
        tmp = folder / f".{name}.{secrets.token_hex(_TAG_HEX)}.tmp"
        try:
            return os.open(tmp, flags, 0o600), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name next to {folder / name}")


def _write_all(fd: int, data: bytes) -> None:
    """``os.write`` until every byte is out (a short write is followed by the error that caused
    it: ENOSPC, EFBIG past a file-size limit, EIO), then fsync."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]
    os.fsync(fd)


def _fsync_folder(folder: Path) -> None:
    try:
        dfd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # some filesystems refuse fsync on a folder; the replace is still atomic
        pass


def write_bank(path, vals: dict, *, force: bool = False) -> Path:
    """Write a bank atomically.

    Parameters
    ----------
    path : str or Path
        Target file; its folder must exist (see :func:`check_output`).
    vals : dict
        From :func:`bank_values`.
    force : bool
        As :func:`check_output`.

    Returns
    -------
    Path
        The target path.

    Raises
    ------
    ConfigError
        The output path is refused (:func:`check_output`); nothing was written.
    BankWriteError
        Writing failed (disk full, file-size limit, I/O error): the temporary file is
        removed and the previous bank, if any, is untouched.
    """
    target = check_output(path, force=force)
    return write_image(target, _bank_image(vals), force=force)  # in memory: a failure there leaves no file


def write_image(path, data: bytes, *, force: bool = False, before_replace=None) -> Path:
    """Write the bytes of a bank file atomically (as :func:`write_bank`, which calls it; also
    ``bankc sign``). Checks, raises and returns as :func:`write_bank`; ``before_replace()``,
    if given, is called just before the replacement (what it raises leaves the target
    untouched and the temporary file removed)."""
    target = check_output(path, force=force)
    folder = _folder(target)
    remove_stale_temp_files(target)
    with held_interrupts() as held:  # a Ctrl-C cannot fall between creating and removing the temp file
        lock = _lock_folder(folder, "shared")  # the mark of a live writer, until the replace
        tmp = None
        try:
            fd, tmp = _create_temp(folder, target.name)
            try:
                os.fchmod(fd, _new_mode(target))
                _write_all(fd, data)
            finally:
                os.close(fd)
            check_output(target, force=force)  # the target may have changed while this wrote
            if before_replace is not None:
                before_replace()
            held.check()  # Ctrl-C while writing: the target stays as it was
            os.replace(tmp, target)
        except BaseException as exc:
            if tmp is not None:
                try:
                    os.unlink(tmp)
                except FileNotFoundError:
                    pass
            if isinstance(exc, OSError) and not isinstance(exc, BankWriteError):
                raise BankWriteError(exc.errno, exc.strerror or str(exc), os.fspath(target)) from exc
            raise
        finally:
            if lock is not None:
                os.close(lock)
        _fsync_folder(folder)
    return target
