"""The bank as a reviewer reads it: :func:`open_bank` -> :class:`BankView`, and strict JSON.

:func:`open_bank` loads the file through :func:`bankc.runtime.read.load_bank`, which
verifies format, version, structure, checksums, digest and meaning and returns everything
it read (layout values, root attributes, the elements the layout does not define): the
review never reads the file a second time.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bankc import format as fmt
from bankc.runtime.read import Bank, BankVersionWarning, load_bank_signed

__all__ = ["BankView", "open_bank", "to_json"]

_ROOT_ATTRS = (fmt.ATTR_FORMAT, fmt.ATTR_VERSION, fmt.ATTR_DIGEST, fmt.ATTR_DIGEST_ALGO)


@dataclass(frozen=True, eq=False)
class BankView:
    """A verified bank with every layout value, for review.

    Attributes
    ----------
    file : str
        Path of the bank.
    bank : Bank
        What the flight runtime reads (validated by :func:`load_bank`).
    values : dict
        Layout path (``bankc.format.LAYOUT``) -> value as stored (rad, s, ...).
    root : dict
        The root attributes: format, format_version, content_digest, content_digest_algorithm.
    notices : tuple of str
        What the reader warned about (a newer minor format version).
    unknown : tuple of str
        HDF5 paths (``/g/d`` or ``/g@a``) the file holds but the layout does not define.
    signature : bankc.runtime.trust.Signature or None
        Unsigned, signed and verified by a trusted key, or signed and intact (no trusted key
        given); a broken signature never gets this far (``load_bank`` refuses it).
    """

    file: str
    bank: Bank
    values: dict
    root: dict
    notices: tuple = ()
    unknown: tuple = ()
    signature: object = None

    @property
    def n_scenarios(self) -> int:
        """S, uncertainty scenarios per grid point (1 without uncertainty axes)."""
        sc = self.values.get("/envelope/scenarios")
        return 1 if sc is None else int(np.shape(sc)[0])

    @property
    def scenarios(self) -> np.ndarray:
        """[inertia scale, mass scale] of each scenario, shape (S, 2)."""
        sc = self.values.get("/envelope/scenarios")
        return np.array([[1.0, 1.0]]) if sc is None else np.asarray(sc, dtype=float)

    @property
    def nominal_scenario(self) -> int:
        """The scenario nearest the nominal vehicle (scales 1, 1): the one point-level views show."""
        return int(np.argmin(np.abs(np.log(self.scenarios)).sum(axis=1)))

    @property
    def model_gap_matrix(self) -> np.ndarray:
        """Pairwise gaps of all K = M * S models, shape (K, K) (bounds where not computed)."""
        return self.values["/gap/matrix"]

    @property
    def model_computed(self) -> np.ndarray:
        """True where the model gap was solved (not a pruning bound), shape (K, K)."""
        c = self.values.get("/gap/computed")
        return np.ones(self.model_gap_matrix.shape, dtype=bool) if c is None else np.asarray(c, dtype=bool)

    @property
    def n_model_pairs(self) -> int:
        """K (K - 1) / 2, the pairs of distinct models."""
        K = self.model_gap_matrix.shape[0]
        return K * (K - 1) // 2

    @property
    def n_pairs_computed(self) -> int:
        """How many of the model pairs were solved (the rest are pruning bounds)."""
        return int(np.triu(self.model_computed, 1).sum())

    def _points(self, arr: np.ndarray) -> np.ndarray:
        S, s0 = self.n_scenarios, self.nominal_scenario
        return arr if S == 1 else arr[s0::S, s0::S]

    @property
    def gap_matrix(self) -> np.ndarray:
        """Pairwise gaps of the grid models, shape (M, M) (the nominal scenario when S > 1)."""
        return self._points(self.model_gap_matrix)

    @property
    def computed(self) -> np.ndarray:
        """:attr:`model_computed` of the grid models, shape (M, M)."""
        return self._points(self.model_computed)

    @property
    def worst_case(self) -> np.ndarray:
        """W[i, k]: largest gap from model k to a scenario model of point i, shape (M, K)."""
        from bankc.compile.reduce import worst_case

        return worst_case(self.model_gap_matrix, self.n_scenarios)

    @property
    def representative_models(self) -> np.ndarray:
        """Model index of each controller's model, shape (Mr,)."""
        r = self.values.get("/reduction/representative_models")
        return self.bank.representatives if r is None else np.asarray(r, dtype=np.int64)

    def point_model(self, j: int) -> int:
        """Model index of grid point j in the nominal scenario."""
        return int(j) * self.n_scenarios + self.nominal_scenario

    @property
    def assignment(self) -> np.ndarray:
        """Controller serving each grid point, shape (M,)."""
        return self.bank.assignment

    @property
    def representatives(self) -> np.ndarray:
        """Grid index of each controller's model, shape (Mr,)."""
        return self.bank.representatives

    @property
    def threshold(self) -> float:
        """delta_th."""
        return float(self.values["/gap@threshold"])

    @property
    def metric(self) -> str:
        return str(self.values["/gap@metric"])

    @property
    def operating_points_deg(self) -> np.ndarray:
        """[roll0, pitch0] of every grid point in degrees, shape (M, 2)."""
        return np.rad2deg(self.bank.operating_points)

    @property
    def n_points(self) -> int:
        return int(self.bank.operating_points.shape[0])

    @property
    def n_controllers(self) -> int:
        return int(self.bank.representatives.size)


def _text(v):
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else v


def open_bank(path, trust=None) -> BankView:
    """Load, verify and read a bank for review.

    Parameters
    ----------
    path : str or os.PathLike
        The bank file.
    trust : optional
        Trusted public keys, as :func:`bankc.runtime.read.load_bank`'s ``trust``.

    Returns
    -------
    BankView

    Raises
    ------
    BankError
        Any subclass :func:`bankc.runtime.read.load_bank` raises: the file is missing, not
        HDF5, not a bankc bank, of an unknown major version, hostile, or corrupt. The
        message names the file and the HDF5 key.
    """
    file = os.fspath(path)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BankVersionWarning)
        bank, signature = load_bank_signed(file, trust=trust)
    notices = []
    for w in caught:
        if issubclass(w.category, BankVersionWarning):
            notices.append(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    values = {k: v for k, v in bank.values.items() if not k.startswith("/@")}
    root = {k: _text(bank.values.get(f"/@{k}")) for k in _ROOT_ATTRS}
    return BankView(file, bank, values, root, tuple(notices), bank.unknown, signature)


def to_json(obj) -> str:
    """Strict JSON text of a result dict (non-finite floats -> null, arrays -> lists)."""

    def clean(x):
        if isinstance(x, dict):
            return {str(k): clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        if isinstance(x, np.ndarray):
            return clean(x.tolist())
        if isinstance(x, (np.bool_, bool)):
            return bool(x)
        if isinstance(x, (np.integer, int)):
            return int(x)
        if isinstance(x, (np.floating, float)):
            return _num(x)
        if isinstance(x, Path):
            return str(x)
        return x

    return json.dumps(clean(obj), allow_nan=False)


def _num(x):
    """A float for JSON: non-finite -> None."""
    x = float(x)
    return x if math.isfinite(x) else None


def _deg(point_rad) -> list:
    return [float(np.rad2deg(a)) for a in point_rad]

