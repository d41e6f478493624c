"""The :class:`Bank`: everything a flight controller reads from a bank file, validated.

A bank that passes its digest can still be wrong (the digest is a plain SHA-256 anyone can
recompute), so the Bank checks the *meaning* of its content before any controller is built
from it, on the full matrices, and refuses with a :class:`bankc.errors.BankFormatError`
naming the HDF5 key (:mod:`bankc.runtime.checks` holds the checks, one function per
family). A Bank that validates is safe to fly: every controller is the MPC of its
representative's model, every QP is strictly convex, the torque set contains 0 and lies
inside what the vehicle's rotors can deliver at hover thrust, and every size lies within
the caps of :mod:`bankc.runtime.checks`, so :class:`bankc.runtime.MMPC` builds quickly.

The attribute list is :data:`bankc.format.BY_FIELD`: the layout items that carry a field
name, taken from the layout itself (:func:`bankc.format.field_specs`), plus where the Bank
came from.
"""

from __future__ import annotations

import types
from dataclasses import InitVar, dataclass, field, fields, make_dataclass

import numpy as np

from bankc import format as fmt
from bankc.errors import BankFormatError
from bankc.format import INPUT_LIMITS, SWITCHING_MODES
from bankc.quadrotor import GRAVITY, Rotors
from bankc.runtime.checks import validate

__all__ = ["Bank", "SWITCHING_MODES", "INPUT_LIMITS"]

MEMORY = "<memory>"

#: Fields that are not numeric arrays, with their conversion.
_SCALARS = {"horizon": int, "lam": float, "sample_time": float, "hysteresis": float,
            "roll_periodic": bool, "envelope_kind": str, "mode": str, "input_limits": str,
            "mass": float, "arm_length": float, "k_thrust": float, "k_torque": float,
            "rotor_speed_min": float, "rotor_speed_max": float}
#: Values of optional items when a file has none (formats 1.0 / 1.1, or no scenarios).
_DEFAULTS = {"input_limits": "fixed", "scenarios": None, "representative_models": None,
             "move_blocks": None, "rotor_positions": None, "rotor_moment_ratios": None}


def _ro(a, dtype) -> np.ndarray:
    out = np.array(a, dtype=dtype, copy=True, order="C")
    out.setflags(write=False)
    return out


#: The fields of every layout item that carries one (``bankc.format.BY_FIELD``), in layout
#: order, optional items (absent from older formats) last with their defaults.
_LayoutFields = make_dataclass("_LayoutFields", fmt.field_specs(fmt.LAYOUT, _DEFAULTS), frozen=True, eq=False)


@dataclass(frozen=True, eq=False)
class Bank(_LayoutFields):
    """A controller bank as read-only arrays (build with :func:`bankc.runtime.load_bank`,
    :meth:`from_values` or the constructor; all validate).

    Symbols: M grid points, S scenarios, K = M S models, Mr controllers, N horizon,
    nc bounded predicted states, ni rows on each input.

    Attributes
    ----------
    operating_points : ndarray, shape (M, 2)
        [roll0, pitch0] in rad; a grid is roll-major (index = i_roll * n_pitch + i_pitch).
    envelope_kind : str
        ``"grid"`` or ``"list"``.
    roll_values, pitch_values : ndarray, shapes (n_roll,), (n_pitch,)
        Grid axes in rad, ascending (empty for a list).
    roll_periodic : bool
        The roll grid wraps around the circle.
    scenarios : ndarray, shape (S, 2), or None
        [inertia scale, mass scale] of the uncertainty scenarios (None: one).
    sample_time : float
        Ts in s.
    model_A, model_B : ndarray, shapes (K, 6, 6), (K, 6, 3)
        The linear model of every grid point and scenario (model k = point * S + scenario).
    representatives : ndarray of int, shape (Mr,)
        Grid index of each controller's model.
    representative_models : ndarray of int, shape (Mr,), or None
        Model index of each controller's model (None: the grid index, S = 1).
    assignment : ndarray of int, shape (M,)
        Controller serving each grid point.
    horizon : int
        N.
    A, B : ndarray, shapes (Mr, 6, 6), (Mr, 6, 3)
        Prediction models: the models of the representatives.
    Q, R, P : ndarray, shapes (Mr, 6, 6), (Mr, 3, 3), (Mr, 6, 6)
        Stage, input and terminal weights.
    Phi, Gamma, H, F : ndarray, shapes (Mr, 6N, 6), (Mr, 6N, 3NB), (Mr, 3NB, 3NB), (Mr, 3NB, 6)
        The condensed QP of eq. 8-9 (:mod:`bankc.mpc`) in the NB free moves.
    K0 : ndarray, shape (Mr, 3, 6)
        Unconstrained first move u0 = K0 e0.
    move_blocks : ndarray of int, shape (NB,), or None
        Lengths of the blocks of constant moves, adding up to N (None: every move free).
    u_min, u_max : ndarray, shape (3,)
        Torque box in N*m (contains 0).
    input_rows : ndarray, shape (ni, 3)
        Unit rows G of ``input_min <= G u_i <= input_max`` on every u_i (rotor limits).
    input_min, input_max : ndarray, shape (ni,)
        N*m at hover thrust; ``input_min <= 0 <= input_max``.
    input_limits : str
        ``"rotor"``: the input rows are the rotor rows of the vehicle and the runtime moves
        their bounds with the commanded thrust; ``"fixed"`` (formats 1.0/1.1): never.
    state_rows : ndarray of int, shape (nc,)
        Rows of X bounded: ``state_min <= X[rows] + x_ref[rows % 6] <= state_max``.
    state_min, state_max : ndarray, shape (nc,)
        rad (rad/s for rate rows); +-inf allowed.
    health_spectral_radius, health_time_constant : ndarray, shape (Mr, M)
        Review figures of the compiler (not used in flight).
    health_own_time_constant : ndarray, shape (Mr,)
    mass, inertia, arm_length, k_thrust, k_torque, rotor_speed_min, rotor_speed_max
        The vehicle (``/vehicle``): kg, kg*m^2 (3, 3), m, N*s^2/rad^2, N*m*s^2/rad^2, rad/s.
    rotor_positions, rotor_moment_ratios : ndarray, shapes (n, 2), (n,), or None
        The rotors of any layout (m, m); None: the "+" rotors of eq. 3.
    lam : float
        Soft-switching lambda in [0, 1].
    mode : str
        ``"weights"``, ``"models"`` or ``"moves"``.
    hysteresis : float
        Selection hysteresis margin in rad (0 = the paper).
    file, format_version, content_digest : str
        Source file (``"<memory>"`` when built in memory), MAJOR.MINOR, verified digest.
    values : Mapping
        Every element read from the file (layout path -> value, and the root attributes
        as ``/@name``), for review tools; empty when built in memory from fields.
    unknown : tuple of str
        HDF5 paths the file holds that the layout does not define.
    """

    file: str = MEMORY
    format_version: str = fmt.FORMAT_VERSION
    content_digest: str | None = None
    values: types.MappingProxyType = field(default_factory=lambda: types.MappingProxyType({}), repr=False)
    unknown: tuple = ()
    #: False for :meth:`single`'s view only: the LMPC baseline flies one controller at every
    #: point, served or not, which is the comparison it exists for (its own model is checked).
    check_served: InitVar[bool] = True

    def __post_init__(self, check_served: bool = True):
        put = object.__setattr__
        put(self, "file", str(self.file))
        for name, item in fmt.BY_FIELD.items():
            value = getattr(self, name)
            if name in _SCALARS:
                try:
                    put(self, name, _SCALARS[name](value))
                except (TypeError, ValueError) as exc:
                    self.bad(name, f"not a {_SCALARS[name].__name__}: {exc}")
            elif value is not None:
                try:
                    put(self, name, _ro(value, np.int64 if item.kind == "i8" else float))
                except (TypeError, ValueError) as exc:
                    self.bad(name, f"not a numeric array: {exc}")
        if self.representative_models is None:
            put(self, "representative_models", self.representatives)
        if not isinstance(self.values, types.MappingProxyType):
            put(self, "values", types.MappingProxyType(dict(self.values)))
        validate(self, served=check_served)

    def bad(self, name: str, message: str):
        """Raise the :class:`BankFormatError` of field ``name`` (named by its HDF5 key)."""
        item = fmt.BY_FIELD.get(name)
        raise BankFormatError(self.file, message, key=item.path if item else name)

    # --- views -----------------------------------------------------------------------------
    @property
    def n_controllers(self) -> int:
        """Mr."""
        return self.A.shape[0]

    @property
    def n_points(self) -> int:
        """M."""
        return self.operating_points.shape[0]

    @property
    def n_scenarios(self) -> int:
        """S."""
        return 1 if self.scenarios is None else self.scenarios.shape[0]

    @property
    def blocks(self) -> tuple:
        """Move blocks as a tuple of NB lengths (N ones without blocking)."""
        return (1,) * self.horizon if self.move_blocks is None else tuple(int(b) for b in self.move_blocks)

    @property
    def n_blocks(self) -> int:
        """NB: the free moves of a plan (the QP has 3 NB variables)."""
        return self.H.shape[1] // 3

    @property
    def rotors(self) -> Rotors:
        """The vehicle's rotors (:class:`bankc.quadrotor.Rotors`, or
        :class:`bankc.quadrotor.Multirotor` for another layout)."""
        return Rotors.of(self)

    @property
    def hover_thrust(self) -> float:
        """m g in N: the thrust of ``MMPC.step`` when none is given."""
        return self.mass * GRAVITY

    def single(self, controller: int) -> Bank:
        """A one-controller view (the LMPC baseline): every grid point served by ``controller``.

        Parameters
        ----------
        controller : int
            Index in 0..Mr-1.
        """
        c = int(controller)
        if not 0 <= c < self.n_controllers:
            raise IndexError(f"controller {c} out of range 0..{self.n_controllers - 1}")
        kw = {f.name: getattr(self, f.name) for f in fields(self)}
        for name in (*fmt.CONTROLLER_FIELDS, "representatives", "representative_models"):
            kw[name] = getattr(self, name)[c:c + 1]
        kw["assignment"] = np.zeros(self.n_points, dtype=np.int64)
        kw["values"] = types.MappingProxyType({})  # a view, not the file: its cover is not the bank's
        return Bank(**kw, check_served=False)

    @classmethod
    def from_values(cls, values: dict, *, file: str = MEMORY, format_version: str = fmt.FORMAT_VERSION,
                    content_digest: str | None = None, unknown: tuple = ()) -> Bank:
        """A Bank from a map of layout paths (``bankc.format.LAYOUT``) to values.

        Raises
        ------
        BankFormatError
            A required element is missing or invalid.
        """
        kw = {}
        for name, item in fmt.BY_FIELD.items():
            if item.path not in values:
                if item.required or name not in _DEFAULTS:
                    raise BankFormatError(file, "required element missing", key=item.path)
                kw[name] = _DEFAULTS[name]
                continue
            v = values[item.path]
            kw[name] = v.decode("utf-8") if isinstance(v, bytes) else v
        return cls(**kw, file=file, format_version=format_version, content_digest=content_digest,
                   values=types.MappingProxyType(dict(values)), unknown=tuple(unknown))
