"""One exception tree for bankc, and the runtime ``Status`` enum.

Every class refines the builtin it is a case of (python-control's habit), so
``except ValueError`` still catches a bad config field.

Tree::

    BankcError
    +-- BankcValueError(ValueError)       bad numbers or shapes handed to an API
    |   +-- ShapeError                    shapes of two systems / matrices disagree
    |   +-- SampleTimeError               continuous vs discrete, or two sample times
    |   +-- NonFiniteError                NaN or Inf in an input
    +-- BankcTypeError(TypeError)         an input of the wrong kind
    +-- ConfigError(ValueError)           a build config field is invalid (names the field path)
    +-- NumericalError(RuntimeError)      a solver or factorization failed offline
    +-- BankWriteError(OSError)           a bank file could not be written (disk full, size limit)
    +-- BankConflictError(RuntimeError)   another process changed the bank while this one wrote it
    +-- BankError(OSError)                a bank file cannot be trusted (names the file and key)
        +-- BankNotFoundError
        +-- BankNotHDF5Error
        +-- BankCorruptError               digest or checksum mismatch, truncated, unreadable
        +-- BankFormatError                not a bankc bank, or a required element missing/wrong
        +-- BankVersionError               unsupported major version
        +-- BankHostileError               links, virtual datasets, unknown filters, absurd shapes
        +-- BankSignatureError             a broken signature, or none by a trusted key (trust=)

The runtime never raises mid-flight; it reports a :class:`Status` instead.
"""

from __future__ import annotations

import enum

__all__ = [
    "BankcError",
    "BankcValueError",
    "ShapeError",
    "SampleTimeError",
    "NonFiniteError",
    "BankcTypeError",
    "ConfigError",
    "NumericalError",
    "BankWriteError",
    "BankConflictError",
    "BankError",
    "BankNotFoundError",
    "BankNotHDF5Error",
    "BankCorruptError",
    "BankFormatError",
    "BankVersionError",
    "BankHostileError",
    "BankSignatureError",
    "Status",
]


class BankcError(Exception):
    """Base of every error bankc raises on purpose."""


class BankcValueError(BankcError, ValueError):
    """A numeric input is invalid (shape, sample time, non-finite entry, ...)."""


class ShapeError(BankcValueError):
    """Two inputs that must agree in shape do not."""


class SampleTimeError(BankcValueError):
    """Continuous and discrete systems mixed, or two different sample times."""


class NonFiniteError(BankcValueError):
    """An input holds NaN or Inf."""


class BankcTypeError(BankcError, TypeError):
    """An input is of a kind bankc cannot use."""


class ConfigError(BankcError, ValueError):
    """A build config is invalid.

    Parameters
    ----------
    path : str
        Dotted path of the offending field, e.g. ``"vehicle.mass"``.
    message : str
        What was wrong and what is allowed.
    """

    def __init__(self, path: str, message: str):
        self.path = path
        self.message = message
        super().__init__(f"{path}: {message}" if path else message)


class NumericalError(BankcError, RuntimeError):
    """An offline numerical step (Riccati equation, SDP, MILP, ...) failed."""


class BankWriteError(BankcError, OSError):
    """Writing a bank failed (ENOSPC, EFBIG past a file-size limit, EIO, ...): the temporary
    file is removed and the previous file at the target is untouched. ``errno`` and
    ``strerror`` are the failed call's, ``filename`` the target."""


class BankConflictError(BankcError, RuntimeError):
    """Another process changed the bank file while this one read or wrote it (two ``bankc
    sign`` of one file at once, a rebuild meanwhile); the message says what is there now."""


class BankError(BankcError, OSError):
    """A bank file cannot be loaded or trusted.

    Parameters
    ----------
    file : str
        Path of the bank file.
    message : str
        What is wrong.
    key : str, optional
        HDF5 path of the offending element, where one applies.
    """

    def __init__(self, file, message: str, key: str | None = None):
        self.file = str(file)
        self.key = key
        self.message = message
        where = f" [{key}]" if key else ""
        super().__init__(f"{self.file}{where}: {message}")

    def __reduce__(self):  # picklable across processes
        return (type(self), (self.file, self.message, self.key))


class BankNotFoundError(BankError, FileNotFoundError):
    """The bank file does not exist."""


class BankNotHDF5Error(BankError):
    """The file is not an HDF5 file."""


class BankCorruptError(BankError):
    """The file is truncated, unreadable, or its digest / checksums do not match."""


class BankFormatError(BankError):
    """The file is HDF5 but not a valid bankc bank (wrong format name, missing or malformed element)."""


class BankVersionError(BankError):
    """The bank's major format version is not supported by this bankc."""


class BankHostileError(BankError):
    """The file holds structure bankc refuses to follow (links, virtual datasets, unknown filters,
    absurd declared shapes)."""


class BankSignatureError(BankError):
    """The bank's signature does not hold (edited after signing, malformed, a degenerate key,
    an HDF5 user block: refused whatever ``trust`` says), is of the first form (signature-1), or (with
    ``load_bank(path, trust=...)``) is missing or by a key not trusted."""


class Status(enum.IntEnum):
    """Outcome of one runtime control step (``MMPC.step``).

    The values are stable and may be logged as integers (``int(s)``, ``f"{s:d}"``);
    ``str(s)`` and ``f"{s}"`` give the name.
    """

    OK = 0
    """QP solved to optimality."""
    OUTSIDE_ENVELOPE = 1
    """Solved, but the attitude lies outside the bank's envelope: the nearest controller was used."""
    FALLBACK_PLAN = 2
    """The solver failed; the shifted previous plan was applied."""
    FALLBACK_GAIN = 3
    """The solver failed and no previous plan remained; the clipped unconstrained gain was applied."""
    INVALID_INPUT = 4
    """x or x_ref held NaN/Inf (or a rate error beyond 1e6 rad/s); zero torque, clipped into
    the bounds, was returned."""
    THRUST_OUT_OF_RANGE = 5
    """Solved, but the commanded thrust lies outside what the rotors can produce (or is not
    finite): the torque limits of the nearest producible thrust (hover for a non-finite one)
    were used."""

    NEAR_SINGULARITY = 6
    """Solved, but the measured pitch lies within ``bankc.quadrotor.SINGULARITY_MARGIN`` (5 deg)
    of +-90 deg, where the Euler kinematics H(eta) of eq. 2 are singular: the linear models,
    the yaw error and the envelope mean little there. Takes precedence over
    THRUST_OUT_OF_RANGE and OUTSIDE_ENVELOPE."""

    def __str__(self) -> str:
        return self.name  # print(res.status) shows FALLBACK_PLAN, not 2

    def __format__(self, spec: str) -> str:
        if spec and spec[-1] in "bcdoxXneEfFgG%":  # a numeric spec formats the value
            return int.__format__(int(self), spec)
        return format(self.name, spec)

    @property
    def ok(self) -> bool:
        """True when the torque came from a solved QP."""
        return self in (Status.OK, Status.OUTSIDE_ENVELOPE, Status.THRUST_OUT_OF_RANGE, Status.NEAR_SINGULARITY)
