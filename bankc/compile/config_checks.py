"""Field checks of the build config: numbers, counts, ranges, matrices, names.

Each takes the dotted path of the field (``"vehicle.mass"``) and the value as parsed from
TOML, and returns the value in the form the config holds (float, int, tuple, ndarray) or
raises :class:`bankc.errors.ConfigError` naming the path and the allowed range. The
tables are assembled from these in :mod:`bankc.compile.config_parse`.
"""

from __future__ import annotations

import math

import numpy as np

from bankc.errors import ConfigError

__all__ = ["finite", "positive", "enum", "open_unit", "count", "matrix", "psd", "closed_range",
           "pitch_range", "operating_pitch", "operating_pitch_range", "OPERATING_PITCH_MAX_DEG",
           "time_limit", "pivots"]


def finite(path: str, value) -> float:
    """A finite number (bool refused), as float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(path, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(path, f"must be finite, got {value!r}")
    return float(value)


def positive(path: str, value) -> float:
    """A finite number > 0, as float."""
    v = finite(path, value)
    if v <= 0:
        raise ConfigError(path, f"must be > 0, got {v!r}")
    return v


def enum(path, value, allowed):
    """``value`` must be one of ``allowed``."""
    if value not in allowed:
        raise ConfigError(path, f"must be one of {', '.join(map(str, allowed))}, got {value!r}")


def open_unit(path, value):
    """A number in the open interval (0, 1), as float."""
    v = finite(path, value)
    if not 0.0 < v < 1.0:
        raise ConfigError(path, f"must lie in the open interval (0, 1), got {v!r}")
    return v


def count(path, value) -> int:
    """An integer in 1..10000."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(path, f"must be an integer, got {value!r}")
    if value < 1:
        raise ConfigError(path, f"must be >= 1, got {value}")
    if value > 10_000:
        raise ConfigError(path, f"must be <= 10000, got {value}")
    return value


def matrix(path: str, value, n: int) -> np.ndarray:
    """A diagonal list or full n x n nested list -> (n, n) float array, finite."""
    if not isinstance(value, list) or not value:
        raise ConfigError(path, f"must be a diagonal of {n} numbers or a {n}x{n} matrix")
    if all(isinstance(r, list) for r in value):
        if len(value) != n or any(len(r) != n for r in value):
            shape = f"{len(value)}x{','.join(str(len(r)) for r in value)}"
            raise ConfigError(path, f"wrong matrix shape; expected {n}x{n}, got {shape}")
        rows = [[finite(f"{path}[{i}][{j}]", x) for j, x in enumerate(r)] for i, r in enumerate(value)]
        return np.array(rows, dtype=float)
    if len(value) != n:
        raise ConfigError(path, f"wrong diagonal length; expected {n} numbers, got {len(value)}")
    return np.diag([finite(f"{path}[{i}]", x) for i, x in enumerate(value)])


def psd(path: str, mat: np.ndarray, *, strict: bool) -> None:
    """``mat`` symmetric positive definite (``strict``) or semidefinite, to a relative 1e-12."""
    # tolerances relative to the matrix's own size: the check is the same in any units
    if not np.allclose(mat, mat.T, rtol=0, atol=1e-12 * np.abs(mat).max()):
        raise ConfigError(path, "must be symmetric")
    eig = np.linalg.eigvalsh(mat)
    scale = np.abs(eig).max()
    if strict and eig.min() <= 1e-12 * scale:
        raise ConfigError(path, f"must be positive definite; smallest eigenvalue {eig.min():.6g}")
    if not strict and eig.min() < -1e-12 * scale:
        raise ConfigError(path, f"must be positive semidefinite; smallest eigenvalue {eig.min():.6g}")


def closed_range(path, value, lo, hi, *, lo_open=False, hi_open=False, what="degrees"):
    """[min, max] inside [lo, hi] (either end open if asked) with min <= max, as a float tuple."""
    a, b = (finite(f"{path}[{i}]", x) for i, x in enumerate(value))
    lo_bad = a <= lo if lo_open else a < lo
    hi_bad = b >= hi if hi_open else b > hi
    left, right = ("(" if lo_open else "["), (")" if hi_open else "]")
    if lo_bad or hi_bad:
        raise ConfigError(path, f"must lie in {left}{lo:g}, {hi:g}{right} {what}, got [{a:g}, {b:g}]")
    if a > b:
        raise ConfigError(path, f"min must not exceed max, got [{a:g}, {b:g}]")
    return (a, b)


#: Largest |pitch| of an operating point, deg. H(eta) of eq. 2 is singular at +-90 deg;
#: its 1/cos(pitch) terms are 57 at 89 deg and 1.9e15 at 90 - 2e-14 deg, where a config
#: that passed a check of (-90, 90) built a bank whose QP Hessian (1.9e29) the runtime
#: refuses. No Euler-angle attitude model is meaningful that close to the singularity.
OPERATING_PITCH_MAX_DEG = 89.0


def operating_pitch(path, value) -> float:
    """The pitch of an operating point, deg, within +-:data:`OPERATING_PITCH_MAX_DEG`."""
    p = finite(path, value)
    if abs(p) > OPERATING_PITCH_MAX_DEG:
        lim = OPERATING_PITCH_MAX_DEG
        raise ConfigError(path, f"must lie within [-{lim:g}, {lim:g}] degrees: H(eta) of eq. 2 is singular "
                                f"at pitch +-90 deg; got {p:g}")
    return p


def operating_pitch_range(path, value):
    """[min, max] pitch of the operating points, deg, within +-:data:`OPERATING_PITCH_MAX_DEG`."""
    a, b = (operating_pitch(f"{path}[{i}]", x) for i, x in enumerate(pitch_range(path, value)))
    return (a, b)


def pitch_range(path, value):
    """[min, max] pitch in degrees strictly inside (-90, 90) (H(eta) of eq. 2 is singular at +-90)."""
    a, b = (finite(f"{path}[{i}]", x) for i, x in enumerate(value))
    if a <= -90.0 or b >= 90.0:
        raise ConfigError(
            path,
            "must lie strictly inside (-90, 90) degrees: the Euler kinematics H(eta) of eq. 2 is "
            f"singular at pitch +-90 deg; got [{a:g}, {b:g}]",
        )
    return closed_range(path, value, -90.0, 90.0, lo_open=True, hi_open=True)


def time_limit(path, value) -> float:
    """Seconds >= 0 (0: no limit)."""
    v = finite(path, value)
    if v < 0:
        raise ConfigError(path, f"must be >= 0 s (0 = no limit), got {v!r}")
    return v


def pivots(path, value) -> int:
    """An integer in 0..10000 (0: automatic)."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(path, f"must be an integer (0 = automatic), got {value!r}")
    if not 0 <= value <= 10_000:
        raise ConfigError(path, f"must lie in 0..10000 (0 = automatic), got {value}")
    return value

