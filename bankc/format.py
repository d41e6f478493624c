"""The bank file format: names, versions, shapes and units of the HDF5 layout.

This module is the contract between the writer (``bankc.compile.write``) and the
reader (``bankc.runtime.read``); both import it and nothing else defines a key.
It imports numpy only. The prose version is ``schemas/bank-format.md``; the
machine-readable one is ``schemas/bank.schema.json``, generated from :data:`LAYOUT` by
:mod:`bankc.format_schema` (``python -m bankc.format_schema``; a test keeps the file equal),
which also holds the file walk the schema validates (``manifest``).

Symbols: ``M`` grid models, ``Mr`` representatives (controllers, the paper's M'),
``N`` horizon, ``NB`` free moves (move blocks; N without blocking), ``n = 6`` states,
``m = 3`` inputs, ``nc`` general inequality rows on the predicted states, ``ni`` rows on
each input u_i (the rotor limits; 0 for a box only).

Integrity
---------
* Root attribute ``content_digest``: SHA-256 (hex) of the canonical content, i.e.
  the elements named by the root attribute ``content_digest_items`` (a 1-D array of
  UTF-8 strings: the sorted HDF5 paths the writer hashed), in that sorted order. The
  writer lists every element of :data:`LAYOUT` it writes except those under
  ``/provenance`` marked ``digest=False`` (build date, library versions); a reader
  hashes exactly the listed paths, so a newer minor version can add digested elements.
  See :func:`canonical_digest` and :func:`digest_items`.
* Every non-scalar numeric dataset is chunked with the fletcher32 filter, so HDF5
  checks each chunk on read; scalars and strings are covered by the digest.
* Every dataset carries a ``units`` attribute (:attr:`Item.units`); physical
  scalars are therefore datasets, not attributes.
* A signed bank (``bankc sign``) carries the root attributes :data:`SIGNATURE_ATTRS`, outside
  the digest; the signature signs :func:`signed_message`: the digest, the root attributes
  and the provenance outside the digest.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

import numpy as np

FORMAT_NAME = "bankc-bank"
FORMAT_VERSION = "1.3"
SUPPORTED_MAJOR = 1

#: Root attributes.
ATTR_FORMAT = "format"
ATTR_VERSION = "format_version"
ATTR_DIGEST = "content_digest"
ATTR_DIGEST_ALGO = "content_digest_algorithm"
ATTR_DIGEST_ITEMS = "content_digest_items"
DIGEST_ALGO = "sha256-bankc-canonical-1"
#: Root attributes of a signed bank (``bankc sign``), outside the digest: the algorithm, the
#: signature (base64 of 64 bytes), the signer's public key (base64 of its 32 raw bytes) and
#: its fingerprint (:func:`bankc.runtime.trust.fingerprint`, a name for people).
ATTR_SIGNATURE = "signature"
ATTR_SIGNATURE_ALGO = "signature_algorithm"
ATTR_SIGNATURE_KEY = "signature_key"
ATTR_SIGNATURE_PUBLIC_KEY = "signature_public_key"
SIGNATURE_ATTRS = (ATTR_SIGNATURE, ATTR_SIGNATURE_ALGO, ATTR_SIGNATURE_KEY, ATTR_SIGNATURE_PUBLIC_KEY)
SIGNATURE_ALGO = "ed25519"
#: First line of the signed message; the first form, "bankc-bank-signature-1" (the content
#: digest alone, no public key in the bank), which this bankc refuses: re-sign such a bank.
SIGNATURE_FORM = "bankc-bank-signature-2"
#: Root attributes a signature covers, in the order of :func:`signed_message`: its own
#: algorithm and key, and every root attribute that says how to read the bank.
SIGNED_ROOT_ATTRS = (ATTR_SIGNATURE_ALGO, ATTR_SIGNATURE_PUBLIC_KEY, ATTR_SIGNATURE_KEY, ATTR_FORMAT,
                     ATTR_VERSION, ATTR_DIGEST_ALGO, ATTR_DIGEST, ATTR_DIGEST_ITEMS)
#: The group whose attributes outside the content digest a signature covers as well: the
#: build date and library versions (every non-digested element of the layout lies there,
#: and so would one a newer minor version adds).
SIGNED_GROUP = "/provenance"


def _signed_text(value) -> str:
    """One value of the signed message as JSON text: a string, a list of strings, null, or
    (anything else) the SHA-256 of its canonical bytes."""
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, np.ndarray) and value.dtype.kind in "OSU" and value.ndim == 1:
        value = [x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x) for x in value]
    if value is None or isinstance(value, str) or (isinstance(value, list) and all(isinstance(x, str) for x in value)):
        return json.dumps(value)
    return json.dumps({"canonical_sha256": hashlib.sha256(_canon_bytes(value)).hexdigest()})


def signed_message(root: dict, outside: dict) -> bytes:
    """The bytes an ed25519 bank signature signs (UTF-8 lines).

    :data:`SIGNATURE_FORM`, then ``/@NAME: VALUE`` for each of :data:`SIGNED_ROOT_ATTRS`
    (VALUE JSON: a string, the list of digested items, or null when absent), then ``PATH:
    VALUE`` for each attribute of :data:`SIGNED_GROUP` outside the content digest, sorted by
    path. JSON text cannot hold a raw newline, so no value can forge a line. With the content
    digest (which covers every digested element) the signature covers everything that
    changes what a bank flies or how it is read: format name and version, the digest, its
    algorithm and item list, and the provenance outside the digest. What it does not cover
    is refused instead: a signed bank has no HDF5 user block.

    Parameters
    ----------
    root : dict
        Root attribute name -> value (text, or a 1-D array of text), as stored.
    outside : dict
        ``/provenance@name`` -> value, for the attributes of that group the digest does not list.
    """
    lines = [SIGNATURE_FORM]
    lines += [f"/@{name}: {_signed_text(root.get(name))}" for name in SIGNED_ROOT_ATTRS]
    lines += [f"{path}: {_signed_text(outside[path])}" for path in sorted(outside)]
    return ("\n".join(lines) + "\n").encode("utf-8")


NX = 6  # states [roll, pitch, yaw, p, q, r]
NU = 3  # inputs [tau_x, tau_y, tau_z]
#: Soft-switching modes (``/switching@mode``): "weights" blends P, Q, R over the horizon
#: (the paper); "models" also blends the prediction models A, B; "moves" blends the first
#: moves of the two controllers' own QPs (:mod:`bankc.runtime.softswitch`).
SWITCHING_MODES = ("weights", "models", "moves")
#: Input-row rules (``/controllers@input_limits``): "rotor" (1.2) recomputes the rows' bounds
#: for the commanded thrust; "fixed" (or absent, 1.0/1.1) keeps the stored bounds.
INPUT_LIMITS = ("fixed", "rotor")
#: Closest two values of a grid axis may lie (rad): the selector's O(1) index arithmetic
#: divides by the spacing (0.2 arc-seconds, far below any attitude grid).
MIN_GRID_SPACING = 1e-6
#: The closed range of the soft-switching lambda (``/switching@lam``).
LAM_RANGE = (0.0, 1.0)


@dataclass(frozen=True)
class Item:
    """One element of the layout.

    Attributes
    ----------
    path : str
        HDF5 path (``/group/name`` for a dataset, ``/group@attr`` for an attribute).
    kind : str
        ``"f8"``, ``"i8"``, ``"str"`` or ``"bool"``.
    shape : tuple of str or int
        Symbolic shape, e.g. ``("M", 6, 6)``; ``()`` for a scalar.
    units : str
        Physical unit, ``"1"`` for dimensionless, ``""`` for non-physical (indices, text).
    doc : str
        One line of what it is.
    required : bool
        A reader refuses a file without it.
    digest : bool
        Part of the content digest.
    field : str or None
        Attribute name of the element on ``bankc.runtime.Bank`` (and, under
        ``/controllers``, on the compiler's ``Controllers``); None if neither holds it.
    """

    path: str
    kind: str
    shape: tuple
    units: str
    doc: str
    required: bool = True
    digest: bool = True
    field: str | None = None

    @property
    def is_attr(self) -> bool:
        return "@" in self.path


def _i(path, kind, shape, units, doc, **kw):
    return Item(path, kind, tuple(shape), units, doc, **kw)


#: Every element of a format 1.2 bank. Symbols: M grid points, S uncertainty scenarios per
#: point, K = M * S models (model k = point * S + scenario; K = M without scenarios), Mr
#: controllers. 1.1 added the optional scenario, pruning and worst-case elements; a 1.0
#: bank is a 1.1 bank without them. 1.2 added ``/controllers@input_limits`` (thrust-aware
#: rotor rows); a 1.1 bank is a 1.2 bank whose input rows stay at their hover bounds. 1.3 added
#: ``/controllers/move_blocks`` (absent: NB = N, every move free) and the switching mode
#: "moves"; a 1.2 bank is a 1.3 bank without them.
LAYOUT: tuple[Item, ...] = (
    # --- provenance -------------------------------------------------------------
    _i("/provenance@bankc_version", "str", (), "", "bankc version that wrote the file", digest=False),
    _i("/provenance@numpy_version", "str", (), "", "numpy version", digest=False),
    _i("/provenance@h5py_version", "str", (), "", "h5py version", digest=False),
    _i("/provenance@hdf5_version", "str", (), "", "HDF5 library version", digest=False),
    _i("/provenance@created_utc", "str", (), "", "build time, ISO 8601 UTC", digest=False),
    _i("/provenance@config_sha256", "str", (), "", "sha256 of the config text"),
    _i("/provenance/config_toml", "str", (), "", "the full build config (TOML), defaults filled in"),
    # --- vehicle ----------------------------------------------------------------
    _i("/vehicle/mass", "f8", (), "kg", "vehicle mass m", field="mass"),
    _i("/vehicle/inertia", "f8", (3, 3), "kg*m^2", "inertia matrix J", field="inertia"),
    _i("/vehicle/arm_length", "f8", (), "m", "arm length l", field="arm_length"),
    _i("/vehicle/k_thrust", "f8", (), "N*s^2/rad^2", "thrust coefficient kT (T_i = kT Omega_i^2)", field="k_thrust"),
    _i("/vehicle/k_torque", "f8", (), "N*m*s^2/rad^2", "rotor drag-torque coefficient kQ", field="k_torque"),
    _i("/vehicle/rotor_speed_min", "f8", (), "rad/s", "lowest rotor speed", field="rotor_speed_min"),
    _i("/vehicle/rotor_speed_max", "f8", (), "rad/s", "highest rotor speed", field="rotor_speed_max"),
    _i("/vehicle/rotor_positions", "f8", ("n_rotors", 2), "m",
       "[px, py] of each rotor (body x forward, y right); absent: the '+' rotors of eq. 3",
       required=False, field="rotor_positions"),
    _i("/vehicle/rotor_moment_ratios", "f8", ("n_rotors",), "m",
       "km of each rotor: yaw torque per thrust, > 0 counter-clockwise seen from above; absent: eq. 3",
       required=False, field="rotor_moment_ratios"),
    # --- envelope ---------------------------------------------------------------
    _i("/envelope/operating_points", "f8", ("M", 2), "rad", "grid operating points [roll0, pitch0]", field="operating_points"),
    _i("/envelope@kind", "str", (), "", "'grid' (regular roll x pitch grid) or 'list'", field="envelope_kind"),
    _i("/envelope/roll_values", "f8", ("n_roll",), "rad", "grid roll values (kind 'grid'; else empty)", field="roll_values"),
    _i("/envelope/pitch_values", "f8", ("n_pitch",), "rad", "grid pitch values (kind 'grid'; else empty)", field="pitch_values"),
    _i("/envelope@roll_periodic", "bool", (), "", "roll grid spans the full circle (wraps)", field="roll_periodic"),
    _i("/envelope/scenarios", "f8", ("S", 2), "1",
       "uncertainty scenarios [inertia scale, mass scale] (absent: one nominal scenario)", required=False, field="scenarios"),
    # --- linear models of every grid point --------------------------------------
    _i("/models/sample_time", "f8", (), "s", "sample time Ts (ZOH)", field="sample_time"),
    _i("/models/A", "f8", ("K", 6, 6), "mixed", "discrete A_m of every model (eq. 7)", field="model_A"),
    _i("/models/B", "f8", ("K", 6, 3), "mixed", "discrete B_m of every model (eq. 7)", field="model_B"),
    _i("/models/A_continuous", "f8", ("K", 6, 6), "mixed", "continuous Jacobian df/dx of eq. 5"),
    _i("/models/B_continuous", "f8", ("K", 6, 3), "mixed", "continuous Jacobian df/du of eq. 5"),
    # --- gap analysis -----------------------------------------------------------
    _i("/gap/matrix", "f8", ("K", "K"), "1",
       "pairwise gap of the models (symmetric, zero diagonal); a lower bound where /gap/computed is false"),
    _i("/gap/peak_frequency", "f8", ("K", "K"), "rad/sample", "frequency of the peak (nu-gap); NaN if n/a"),
    _i("/gap/computed", "bool", ("K", "K"), "",
       "true where the gap was solved, false where pruning stored a triangle-inequality lower bound "
       "(>= threshold); absent: all solved", required=False),
    _i("/gap/pivots", "i8", ("n_pivots",), "", "models whose gaps gave the pruning bounds", required=False),
    _i("/gap@metric", "str", (), "", "'nugap' or 'gap'"),
    _i("/gap@solver", "str", (), "", "'sdp' or 'hamiltonian'"),
    _i("/gap@threshold", "f8", (), "1", "threshold delta_th"),
    # --- reduction ----------------------------------------------------------------
    _i("/reduction/representatives", "i8", ("Mr",), "", "grid index of each controller's model", field="representatives"),
    _i("/reduction/representative_models", "i8", ("Mr",), "",
       "model index of each controller's model (absent: equal to the grid index)", required=False, field="representative_models"),
    _i("/reduction/worst_case_gap", "f8", ("M",), "1",
       "gap from each point's controller model to the farthest scenario model of the point", required=False),
    _i("/reduction/assignment", "i8", ("M",), "", "controller index serving each grid point", field="assignment"),
    _i("/reduction/coverage_radius", "f8", ("Mr",), "1", "largest gap from a representative to its points"),
    _i("/reduction@method", "str", (), "", "'exact', 'greedy' or 'sequential'"),
    # --- controllers (condensed MPC of eq. 8-9) ---------------------------------
    _i("/controllers@horizon", "i8", (), "", "prediction horizon N", field="horizon"),
    _i("/controllers/A", "f8", ("Mr", 6, 6), "mixed", "prediction model A", field="A"),
    _i("/controllers/B", "f8", ("Mr", 6, 3), "mixed", "prediction model B", field="B"),
    _i("/controllers/Q", "f8", ("Mr", 6, 6), "mixed", "stage state weight Q", field="Q"),
    _i("/controllers/R", "f8", ("Mr", 3, 3), "mixed", "stage input weight R", field="R"),
    _i("/controllers/P", "f8", ("Mr", 6, 6), "mixed", "terminal weight P", field="P"),
    _i("/controllers/Phi", "f8", ("Mr", "6N", 6), "1", "free response: X = Phi e0 + Gamma U", field="Phi"),
    _i("/controllers/Gamma", "f8", ("Mr", "6N", "3NB"), "mixed", "forced response of the free moves (Gamma T)", field="Gamma"),
    _i("/controllers/H", "f8", ("Mr", "3NB", "3NB"), "mixed", "QP Hessian T' (Gamma' Qbar Gamma + Rbar) T (SPD)", field="H"),
    _i("/controllers/F", "f8", ("Mr", "3NB", 6), "mixed", "QP linear term q = F e0", field="F"),
    _i("/controllers/K0", "f8", ("Mr", 3, 6), "mixed", "unconstrained first-move gain u0 = K0 e0", field="K0"),
    _i("/controllers/move_blocks", "i8", ("NB",), "",
       "lengths of the blocks over which the N moves are held constant (they add up to N); "
       "absent: every move free (NB = N)", required=False, field="move_blocks"),
    _i("/controllers/u_min", "f8", (3,), "N*m", "lower torque bound (outer box of the input rows)", field="u_min"),
    _i("/controllers/u_max", "f8", (3,), "N*m", "upper torque bound (outer box of the input rows)", field="u_max"),
    _i("/controllers/input_rows", "f8", ("ni", 3), "1",
       "unit rows G of input_min <= G u_i <= input_max on every u_i (rotor limits of eq. 3); "
       "ni = 0: the box alone (1.0/1.1 banks only)", field="input_rows"),
    _i("/controllers/input_min", "f8", ("ni",), "N*m", "lower bound of each input row at hover thrust (<= 0)", field="input_min"),
    _i("/controllers/input_max", "f8", ("ni",), "N*m", "upper bound of each input row at hover thrust (>= 0)", field="input_max"),
    _i("/controllers@input_limits", "str", (), "",
       "'rotor': the input rows are the rotor rows of /vehicle and their bounds follow the commanded "
       "thrust; 'fixed' (or absent, formats 1.0/1.1): the stored bounds always", required=False, field="input_limits"),
    _i("/controllers/state_rows", "i8", ("nc",), "", "indices into X (6N) of the bounded predicted states", field="state_rows"),
    _i("/controllers/state_min", "f8", ("nc",), "rad", "lower bound of each bounded predicted state", field="state_min"),
    _i("/controllers/state_max", "f8", ("nc",), "rad", "upper bound of each bounded predicted state", field="state_max"),
    _i("/controllers/health_spectral_radius", "f8", ("Mr", "M"), "1",
       "spectral radius of A_j + B_j K0_c for controller c and grid model j (NaN if j not served by c)", field="health_spectral_radius"),
    _i("/controllers/health_time_constant", "f8", ("Mr", "M"), "s",
       "slowest closed-loop time constant -Ts/ln(rho) (inf if rho >= 1; NaN if not served)", field="health_time_constant"),
    _i("/controllers/health_own_time_constant", "f8", ("Mr",), "s", "slowest time constant on its own model", field="health_own_time_constant"),
    # --- switching -----------------------------------------------------------------
    _i("/switching@lam", "f8", (), "1", "soft-switching lambda in [0, 1]", field="lam"),
    _i("/switching@mode", "str", (), "", "'weights' (paper), 'models' (also blends A, B) or 'moves' "
       "(blends the two controllers' first moves)", field="mode"),
    _i("/switching/hysteresis", "f8", (), "rad", "selection hysteresis margin (0 = paper)", field="hysteresis"),
)

BY_PATH = {it.path: it for it in LAYOUT}
#: Items held by ``bankc.runtime.Bank``, by attribute name.
BY_FIELD = {it.field: it for it in LAYOUT if it.field}
#: Attribute names of the per-controller arrays (leading dimension Mr, under /controllers).
CONTROLLER_FIELDS = tuple(it.field for it in LAYOUT
                          if it.path.startswith("/controllers/") and it.shape[:1] == ("Mr",))

#: What a rebuild of one config reproduces. On the same machine with the same library
#: versions: the same content digest. With another BLAS, CPU or solver version the solvers'
#: round-off differs (the SDP gap values by about 1e-8), and with it the digest, not the bank:
#: ``bankc diff --check`` (:func:`bankc.review.equal_within`) compares every digested element,
#: strings, integers and booleans exactly (the config, representatives, assignment), the gap
#: values REBUILD_GAP_VALUES to REBUILD_GAP_TOL absolute (the committed banks' gaps lie 5.6e-3
#: or more from their threshold), every other float to REBUILD_RTOL relative to
#: max(1, max |value|) (round-off moves their last digits), and not REBUILD_NOT_COMPARED:
#: ill-conditioned functions of compared elements that the runtime does not read (a peak
#: frequency is where a flat maximum lies and moves by about the square root of a change of
#: the gap; a time constant -Ts / ln(rho) multiplies a change of the spectral radius rho by
#: 1 / (1 - rho), some 3e5 on the paper bank). schemas/bank-format.md says the same to users.
REBUILD_GAP_TOL = 1e-6
REBUILD_RTOL = 1e-9
REBUILD_GAP_VALUES = ("/gap/matrix", "/reduction/worst_case_gap", "/reduction/coverage_radius")
REBUILD_NOT_COMPARED = ("/gap/peak_frequency", "/controllers/health_time_constant",
                        "/controllers/health_own_time_constant")


_FIELD_TYPES = {"f8": np.ndarray, "i8": np.ndarray, "bool": np.ndarray, "str": str}
_SCALAR_TYPES = {"f8": float, "i8": int, "bool": bool, "str": str}


def field_specs(items, defaults: dict | None = None) -> list[tuple]:
    """``dataclasses.make_dataclass`` field specs of layout ``items`` (those with a field).

    The dataclasses that hold layout elements (the compiler's ``Controllers``, the runtime's
    ``Bank``) take their fields from here, so their attribute lists are the layout's.

    Parameters
    ----------
    items : iterable of Item
    defaults : dict, optional
        Field name -> default; those fields come last (dataclass order), the others are
        required, in layout order.

    Returns
    -------
    list of (name, type) or (name, type, dataclasses.Field)
    """
    defaults = defaults or {}
    required, optional = [], []
    for it in items:
        if not it.field:
            continue
        kind = (_SCALAR_TYPES if it.shape == () else _FIELD_TYPES)[it.kind]
        if it.field in defaults:
            optional.append((it.field, kind, dataclasses.field(default=defaults[it.field])))
        else:
            required.append((it.field, kind))
    return required + optional


def split_path(path: str) -> tuple[str, str | None]:
    """Split ``'/g@attr'`` into ``('/g', 'attr')`` and ``'/g/d'`` into ``('/g/d', None)``."""
    if "@" in path:
        obj, attr = path.split("@", 1)
        return (obj or "/"), attr
    return path, None


def _canon_bytes(value) -> bytes:
    """Bytes of one value in a platform-independent canonical form."""
    if isinstance(value, bytes):
        value = value.decode("utf-8")
    if isinstance(value, str):
        return b"s" + value.encode("utf-8")
    arr = np.asarray(value)
    if arr.dtype.kind in "SUO":
        items = [x.decode("utf-8") if isinstance(x, bytes) else str(x) for x in arr.ravel()]
        return b"S" + json.dumps([list(arr.shape), items]).encode("utf-8")
    if arr.dtype.kind == "b":
        arr = arr.astype("u1")
        tag = b"b"
    elif arr.dtype.kind in "iu":
        arr = arr.astype("<i8")
        tag = b"i"
    else:
        arr = arr.astype("<f8")
        tag = b"f"
    head = json.dumps(list(arr.shape)).encode("utf-8")
    return tag + head + b"|" + np.ascontiguousarray(arr).tobytes()


def digest_items(values: dict) -> list[str]:
    """The sorted paths the writer hashes: the ``digest=True`` layout items present in ``values``.

    Parameters
    ----------
    values : dict
        Map from layout path to value.

    Returns
    -------
    list of str
        Stored as the root attribute ``content_digest_items``.
    """
    return sorted(it.path for it in LAYOUT if it.digest and it.path in values)


def canonical_digest(values: dict, paths=None) -> str:
    """SHA-256 hex digest of the canonical content.

    Parameters
    ----------
    values : dict
        Map from HDF5 path (``/g/d``, ``/g@a``) to value, as written or as read.
    paths : iterable of str, optional
        The paths to hash (a file's ``content_digest_items``); each must be in
        ``values``. Default: :func:`digest_items` of ``values``.

    Returns
    -------
    str
        64 hex characters.
    """
    h = hashlib.sha256()
    h.update(f"{FORMAT_NAME}/{FORMAT_VERSION.split('.')[0]}\n".encode())
    for path in sorted(digest_items(values) if paths is None else paths):
        h.update(path.encode("utf-8") + b"\0")
        payload = _canon_bytes(values[path])
        h.update(len(payload).to_bytes(8, "little"))
        h.update(payload)
    return h.hexdigest()
