"""Issue 7, item 5: absurd build configs through the real ``bankc build``, and valid ones.

Invalid configs are one mutation of a valid example (``examples/paper.toml`` or
``examples/tuned.toml``): a non-finite number, a value outside its documented range, an
indefinite or non-symmetric matrix, a singular or empty pitch envelope, a wrong type, an
unknown key, a missing required key. Each must end ``bankc build`` with exit code 2, a
message naming the mutated field by its dotted path, and an empty output folder. Valid
configs are drawn inside the documented ranges (docs/config.md) and must pass
validation. The strategies are shared with ``tests/test_reliability_config.py``.

    python -m tests.stress.configs --invalid 10000 --valid 5000 --subprocess 20

prints one row per mutation kind (tried / rejected cleanly / wrong field / wrong accepts
/ crashes) and the valid-config counts.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hypothesis import strategies as st

from bankc.format import MIN_GRID_SPACING

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = {name: ROOT / "examples" / f"{name}.toml" for name in ("paper", "tuned")}
INF = math.inf


def base_config(name: str) -> dict:
    """One example config, parsed (a fresh copy)."""
    return tomllib.loads(EXAMPLES[name].read_text("utf-8"))


# ----------------------------------------------------------------------------- TOML out


def _key(k: str) -> str:
    return k if k.replace("_", "a").isalnum() and k.isascii() else json.dumps(k)


def toml_value(v) -> str:
    """TOML for any value a mutation produces (NaN and Inf included; dicts inline)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # ASCII-only escapes, valid TOML basic strings
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    return "[" + ", ".join(toml_value(x) for x in v) + "]"


def to_toml(d: dict) -> str:
    """A config dict as TOML text: top-level non-tables first, then one table per section."""
    lines = [f"{_key(k)} = {toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for sec, table in d.items():
        if isinstance(table, dict):
            lines.append(f"[{_key(sec)}]")
            lines.extend(f"{_key(k)} = {toml_value(v)}" for k, v in table.items())
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------- invalid configs


@dataclass
class Case:
    """One invalid config: which example, which mutation, the field it breaks."""

    base: str
    kind: str
    path: str  # dotted path of the field the message must name
    config: dict

    def __repr__(self):  # hypothesis prints this on failure
        return f"Case({self.base}, {self.kind}, {self.path}, {to_toml(self.config)!r})"


def _set(d: dict, path: str, value) -> dict:
    *head, last = path.split(".")
    node = d
    for k in head:
        node = node.setdefault(k, {})
    node[last] = value
    return d


def _get(d: dict, path: str):
    node = d
    for k in path.split("."):
        node = node[k]
    return node


def _schema_keys() -> dict:
    from bankc.compile.config import config_schema

    return {sec: sorted(v.get("properties", {})) for sec, v in config_schema()["properties"].items()}


#: Top-level sections and their keys (the schema's ``properties``).
SECTIONS = _schema_keys()
REQUIRED = ["vehicle", "envelope", "vehicle.mass", "vehicle.inertia", "vehicle.arm_length",
            "vehicle.k_thrust", "vehicle.k_torque"]

#: Number fields: (lo, hi, lo_open, hi_open), the documented range.
NUMBERS = {
    "vehicle.mass": (0.0, INF, True, True),
    "vehicle.arm_length": (0.0, INF, True, True),
    "vehicle.k_thrust": (0.0, INF, True, True),
    "vehicle.k_torque": (0.0, INF, True, True),
    "vehicle.rotor_speed_min": (0.0, INF, False, True),
    "vehicle.rotor_speed_max": (0.0, INF, True, True),
    "model.sample_time": (0.0, 1.0, True, False),
    "gap.threshold": (0.0, 1.0, True, True),
    "switching.lam": (0.0, 1.0, False, False),
    "switching.hysteresis_deg": (0.0, 90.0, False, True),
}
#: Integer fields: documented [lo, hi].
INTEGERS = {"envelope.roll_count": (1, 10_000), "envelope.pitch_count": (1, 10_000),
            "mpc.horizon": (1, 200)}
ENUMS = {"vehicle.torque_limits": ("mixer", "box"), "gap.metric": ("nugap", "gap"),
         "gap.solver": ("sdp", "hamiltonian"), "reduction.method": ("exact", "greedy", "sequential"),
         "switching.mode": ("weights", "models")}
#: Matrix fields: (size, strictly positive definite).
MATRICES = {"vehicle.inertia": (3, True), "mpc.Q": (6, False), "mpc.P": (6, False),
            "mpc.R": (3, True)}
#: Angle ranges: (lo, hi, open at both ends).
#: Operating points keep |pitch| <= 89 deg (bankc.compile.config_checks.OPERATING_PITCH_MAX_DEG);
#: state bounds may reach (but not touch) +-90.
RANGES = {"envelope.roll_deg": (-180.0, 180.0, False), "envelope.pitch_deg": (-89.0, 89.0, False),
          "mpc.roll_bounds_deg": (-180.0, 180.0, False), "mpc.pitch_bounds_deg": (-90.0, 90.0, True)}

non_finite = st.sampled_from([math.nan, INF, -INF])
key_names = st.from_regex(r"[a-z][a-z0-9_]{0,11}", fullmatch=True)
junk_strings = st.sampled_from(["", "1.0", "nan", "ten", "0x10", "dare ", "[1, 2]"])


def wrong_types(kind: str):
    """Values of the wrong TOML type for a field of this kind ("number", "int", "list", "str")."""
    scalars = st.one_of(st.booleans(), junk_strings, st.builds(dict, a=st.integers(0, 3)))
    if kind == "number":
        return st.one_of(scalars, st.lists(st.floats(0.1, 10.0), min_size=1, max_size=3))
    if kind == "int":
        return st.one_of(scalars, st.floats(-1e6, 1e6).filter(lambda x: x != int(x)),
                         st.lists(st.integers(1, 9), min_size=1, max_size=2))
    if kind == "str":
        return st.one_of(st.booleans(), st.floats(allow_nan=False), st.integers(-5, 5),
                         st.lists(junk_strings, min_size=1, max_size=2))
    return st.one_of(scalars, st.floats(-1e3, 1e3))  # "list"


def _out_of_range(lo, hi, lo_open, hi_open):
    below = st.floats(max_value=lo, exclude_max=not lo_open, allow_nan=False, allow_infinity=False)
    opts = [below]
    if hi < INF:
        opts.append(st.floats(min_value=hi, exclude_min=not hi_open, allow_nan=False,
                              allow_infinity=False))
    return st.one_of(opts)


@st.composite
def _number_case(draw, base):
    path = draw(st.sampled_from(sorted(NUMBERS)))
    how = draw(st.sampled_from(["non-finite", "out of range", "wrong type"]))
    if how == "non-finite":
        value = draw(non_finite)
    elif how == "out of range":
        value = draw(_out_of_range(*NUMBERS[path]))
        if path == "vehicle.rotor_speed_min" and value == 0.0:  # -0.0 is 0 and allowed
            value = -1.0
    else:
        value = draw(wrong_types("number"))
    return Case(base, f"number {how}", path, _set(base_config(base), path, value))


@st.composite
def _hover_case(draw, base):
    """Rotor limits that cannot hold the hover speed (about 361 rad/s for the examples)."""
    d = base_config(base)
    if draw(st.booleans()):
        path, value = "vehicle.rotor_speed_max", draw(st.floats(1e-3, 361.0))
    else:
        path, value = "vehicle.rotor_speed_min", draw(st.floats(362.0, 1e4))
        d["vehicle"]["rotor_speed_max"] = max(value * 1.5, 700.0)
    return Case(base, "number cannot hover", path, _set(d, path, value))


@st.composite
def _integer_case(draw, base):
    path = draw(st.sampled_from(sorted(INTEGERS)))
    lo, hi = INTEGERS[path]
    if draw(st.booleans()):
        value = draw(st.one_of(st.integers(-2**63, lo - 1), st.integers(hi + 1, 2**63 - 1)))
        how = "out of range"
    else:
        value = draw(wrong_types("int"))
        how = "wrong type"
    return Case(base, f"integer {how}", path, _set(base_config(base), path, value))


@st.composite
def _enum_case(draw, base):
    path = draw(st.sampled_from(sorted(ENUMS)))
    value = draw(st.one_of(key_names.filter(lambda s: s not in ENUMS[path]), wrong_types("str"),
                           st.sampled_from([v.upper() for v in ENUMS[path]])))
    return Case(base, "enum", path, _set(base_config(base), path, value))


def _symmetric(draw, n, eigs):
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    V, _ = np.linalg.qr(rng.normal(size=(n, n)))
    S = V @ np.diag(eigs) @ V.T
    return 0.5 * (S + S.T)


@st.composite
def _matrix_case(draw, base):
    path = draw(st.sampled_from(sorted(MATRICES)))
    n, strict = MATRICES[path]
    scale = 10.0 ** draw(st.integers(-9, 6))
    eigs = [scale * draw(st.floats(0.5, 2.0)) for _ in range(n)]
    how = draw(st.sampled_from(["indefinite diagonal", "indefinite", "non-symmetric", "shape",
                                "non-finite entry", "wrong type"]))
    if how == "indefinite diagonal":
        i = draw(st.integers(0, n - 1))
        # a zero entry is only wrong where positive definiteness is required
        eigs[i] = -scale * draw(st.floats(1e-6, 2.0)) if not strict or draw(st.booleans()) else 0.0
        value = [float(e) for e in eigs]
    elif how == "indefinite":
        eigs[draw(st.integers(0, n - 1))] = -scale * draw(st.floats(1e-6, 2.0))
        value = _symmetric(draw, n, eigs).tolist()
    elif how == "non-symmetric":
        S = _symmetric(draw, n, eigs)
        i, j = draw(st.sampled_from([(i, j) for i in range(n) for j in range(n) if i != j]))
        S[i, j] += scale * draw(st.floats(1e-8, 1.0)) * draw(st.sampled_from([-1.0, 1.0]))
        value = S.tolist()
    elif how == "shape":
        m = draw(st.sampled_from([k for k in range(0, n + 3) if k != n]))
        value = draw(st.sampled_from([[scale] * m, [[scale] * m] * m, [[scale] * n] * m,
                                      [[scale] * n] * (n - 1) + [[scale] * (n - 1)]]))
    elif how == "non-finite entry":
        value = [float(e) for e in eigs]
        value[draw(st.integers(0, n - 1))] = draw(non_finite)
        if draw(st.booleans()):
            value = np.diag(value).tolist()
            value[0][0] = draw(non_finite)
    else:
        value = draw(st.one_of(wrong_types("list"),
                               st.just([True] * n), st.just(["1"] * n),
                               st.just([[[scale]] * n] * n)))
        if path == "mpc.P" and draw(st.booleans()):
            value = draw(st.sampled_from(["DARE", "riccati", "dare "]))
    return Case(base, f"matrix {how}", path, _set(base_config(base), path, value))


@st.composite
def _range_case(draw, base):
    path = draw(st.sampled_from(sorted(RANGES)))
    lo, hi, open_ = RANGES[path]
    inside = st.floats(lo, hi, exclude_min=open_, exclude_max=open_)
    how = draw(st.sampled_from(["reversed", "outside", "singular pitch", "non-finite", "length",
                                "wrong type", "zero width"]))
    d = base_config(base)
    if how == "reversed":
        a, b = sorted((draw(inside), draw(inside)))
        if a == b:
            b = a + 1e-6 if a + 1e-6 < hi else a
            a = b - 1.0
        value = [b, a]
    elif how in ("outside", "singular pitch"):
        if how == "singular pitch" and not open_:
            path = path.replace("roll", "pitch")
            lo, hi, open_ = RANGES[path]
            inside = st.floats(lo, hi, exclude_min=True, exclude_max=True)
        if open_:
            edge = draw(st.sampled_from([90.0, 90.0 + 1e-9, 135.0, 1e300]))
        else:
            edge = draw(st.floats(hi, 1e300, exclude_min=True))
        sign = draw(st.sampled_from([-1.0, 1.0]))
        value = [-edge, draw(inside)] if sign < 0 else [draw(inside), edge]
        value = sorted(value)
    elif how == "non-finite":
        value = [draw(inside), draw(inside)]
        value.sort()
        value[draw(st.integers(0, 1))] = draw(non_finite)
    elif how == "length":
        value = draw(st.lists(inside, min_size=0, max_size=4).filter(lambda v: len(v) != 2))
    elif how == "wrong type":
        value = draw(st.one_of(wrong_types("list"), st.just(["-60", "60"]), st.just([[0.0], [1.0]]),
                               st.just([True, False])))
    else:  # a zero-width range needs count 1
        if not path.startswith("envelope"):
            path = draw(st.sampled_from(["envelope.roll_deg", "envelope.pitch_deg"]))
        a = draw(st.floats(-89.0, 89.0))
        value = [a, a]
        _set(d, path.replace("_deg", "_count"), draw(st.integers(2, 10_000)))
    return Case(base, f"range {how}", path, _set(d, path, value))


@st.composite
def _points_case(draw, base):
    d = base_config(base)
    pts = draw(st.lists(st.tuples(st.floats(-179.0, 180.0), st.floats(-89.0, 89.0)).map(list),
                        min_size=1, max_size=6, unique_by=lambda p: tuple(p)))
    how = draw(st.sampled_from(["singular pitch", "roll outside", "non-finite", "duplicate",
                                "with grid keys", "empty", "point shape"]))
    path = "envelope.points_deg"
    i = draw(st.integers(0, len(pts) - 1))
    if how == "singular pitch":
        pts[i][1] = draw(st.sampled_from([1.0, -1.0])) * draw(st.sampled_from([89.5, 90.0 - 2e-14, 90.0, 90.5, 1e9]))
    elif how == "roll outside":
        pts[i][0] = draw(st.sampled_from([-180.0, -180.5, 180.0 + 1e-9, 720.0, -1e300]))
    elif how == "non-finite":
        pts[i][draw(st.integers(0, 1))] = draw(non_finite)
    elif how == "duplicate":
        pts.append(list(pts[i]))
    elif how == "empty":
        pts = []
    elif how == "point shape":
        pts[i] = pts[i][:1] if draw(st.booleans()) else pts[i] + [0.0]
    d["envelope"] = {"points_deg": pts}
    if how == "with grid keys":
        key = draw(st.sampled_from(["roll_deg", "roll_count", "pitch_deg", "pitch_count"]))
        d["envelope"][key] = base_config(base)["envelope"][key]
        path = f"envelope.{key}"
    return Case(base, f"points {how}", path, d)


@st.composite
def _torque_bounds_case(draw, base):
    d = base_config(base)
    good = [draw(st.floats(0.01, 10.0)) for _ in range(3)]
    how = draw(st.sampled_from(["non-positive", "non-finite", "length", "with mixer"]))
    path = "vehicle.torque_bounds"
    d["vehicle"]["torque_limits"] = "box"
    if how == "non-positive":
        good[draw(st.integers(0, 2))] = draw(st.floats(max_value=0.0, allow_infinity=False))
    elif how == "non-finite":
        good[draw(st.integers(0, 2))] = draw(non_finite)
    elif how == "length":
        good = good[:draw(st.sampled_from([0, 1, 2]))] or good + [1.0]
    else:
        d["vehicle"]["torque_limits"] = "mixer"
        path = "vehicle.torque_limits"
    d["vehicle"]["torque_bounds"] = good
    return Case(base, f"torque_bounds {how}", path, d)


@st.composite
def _structure_case(draw, base):
    d = base_config(base)
    how = draw(st.sampled_from(["unknown key", "missing key", "section type"]))
    if how == "unknown key":
        where = draw(st.sampled_from(["", *SECTIONS]))
        allowed = SECTIONS.get(where, list(SECTIONS))
        key = draw(key_names.filter(lambda k: k not in allowed))
        value = draw(st.one_of(st.floats(0, 1), st.booleans(), junk_strings,
                               st.builds(dict, x=st.integers(0, 2))))
        if where:
            d.setdefault(where, {})[key] = value
            path = f"{where}.{key}"
        else:
            d[key] = value if draw(st.booleans()) else {"x": 1}
            path = key
    elif how == "missing key":
        path = draw(st.sampled_from(REQUIRED))
        *head, last = path.split(".")
        (_get(d, head[0]) if head else d).pop(last)
    else:
        path = draw(st.sampled_from(sorted(SECTIONS)))
        d[path] = draw(st.one_of(st.floats(-1, 1), st.booleans(), junk_strings,
                                 st.lists(st.integers(0, 3), max_size=2)))
    return Case(base, f"structure {how}", path, d)


@st.composite
def _dare_case(draw, base):
    """P = "dare" with a Q that leaves an attitude angle unweighted (PSD, valid otherwise)."""
    scale = 10.0 ** draw(st.integers(-9, 6))
    eigs = [scale * draw(st.floats(0.5, 2.0)) for _ in range(6)]
    d = base_config(base)
    if draw(st.booleans()):  # a zero angle entry on the diagonal
        eigs[draw(st.integers(0, 2))] = 0.0
        Q = [float(e) for e in eigs]
    else:  # a full PSD matrix whose angle block has a null direction
        rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
        v = rng.normal(size=3)
        v /= np.linalg.norm(v)
        angles = scale * (np.eye(3) - np.outer(v, v))
        Q = np.zeros((6, 6))
        Q[:3, :3], Q[3:, 3:] = angles, np.diag(eigs[3:])
        Q = (0.5 * (Q + Q.T)).tolist()
    d.setdefault("mpc", {})["P"] = "dare"
    d["mpc"]["Q"] = Q
    d["mpc"].pop("yaw_weight", None)
    return Case(base, "dare without an angle weight", "mpc.Q", d)


_CASES = [_number_case, _hover_case, _integer_case, _enum_case, _matrix_case, _range_case,
          _points_case, _torque_bounds_case, _structure_case, _dare_case]


def invalid_cases():
    """Strategy: one invalid config (a :class:`Case`) from one mutation of an example."""
    bases = st.sampled_from(sorted(EXAMPLES))
    return bases.flatmap(lambda b: st.one_of([c(b) for c in _CASES]))


# ----------------------------------------------------------------------------- valid configs


def _log_uniform(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)


@st.composite
def _psd(draw, n, strict, scale_lo=1e-9, scale_hi=1e9):
    scale = draw(_log_uniform(scale_lo, scale_hi))
    lo = 1e-6 if strict else 0.0
    eigs = [scale * draw(st.floats(lo, 1.0)) for _ in range(n)]
    if strict:
        eigs[0] = scale  # condition number <= 1e6
    if draw(st.booleans()):
        return [float(e) for e in eigs]
    return _symmetric(draw, n, eigs).tolist() if strict else _psd_full(draw, n, scale)


def _psd_full(draw, n, scale):
    """A full PSD matrix M M' / |M|^2 of rank 1..n, exactly symmetric."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    M = rng.normal(size=(n, draw(st.integers(1, n))))
    S = scale * (M @ M.T) / np.sum(M * M)
    return (0.5 * (S + S.T)).tolist()


@st.composite
def _angle_range(draw, lo, hi, open_):
    inside = st.floats(lo, hi, exclude_min=open_, exclude_max=open_)
    a, b = sorted((draw(inside), draw(inside)))
    return [a, b]


@st.composite
def valid_configs(draw):
    """Strategy: a config dict inside every documented range (docs/config.md)."""
    mass = draw(_log_uniform(1e-3, 1e3))
    k_thrust = draw(_log_uniform(1e-9, 1e-2))
    hover = math.sqrt(mass * 9.81 / (4.0 * k_thrust))
    vehicle = {
        "mass": mass,
        "inertia": draw(_psd(3, True, 1e-7, 1e3)),
        "arm_length": draw(_log_uniform(1e-2, 10.0)),
        "k_thrust": k_thrust,
        "k_torque": draw(_log_uniform(1e-10, 1e-2)),
    }
    if draw(st.booleans()):
        vehicle["rotor_speed_min"] = hover * draw(st.floats(0.0, 0.999))
    vehicle["rotor_speed_max"] = hover * draw(st.floats(1.001, 100.0))
    kind = draw(st.sampled_from(["mixer", "box", None]))
    if kind != "mixer" and draw(st.booleans()):
        vehicle["torque_bounds"] = [draw(_log_uniform(1e-6, 1e3)) for _ in range(3)]
    if kind is not None:
        vehicle["torque_limits"] = kind
    if draw(st.booleans()):
        pts = draw(st.lists(st.tuples(st.floats(-180.0, 180.0, exclude_min=True),
                                      st.floats(-89.0, 89.0)),
                            min_size=1, max_size=30, unique=True))
        envelope = {"points_deg": [list(p) for p in pts]}
    else:
        envelope = {}
        for axis, (lo, hi, open_) in (("roll", RANGES["envelope.roll_deg"]),
                                      ("pitch", RANGES["envelope.pitch_deg"])):
            rng_ = draw(_angle_range(lo, hi, open_))
            # at most as many values as keep them MIN_GRID_SPACING apart (the reader's rule)
            most = min(10_000, int(math.radians(rng_[1] - rng_[0]) / (1.001 * MIN_GRID_SPACING)) + 1)
            count = 1 if rng_[0] == rng_[1] else draw(st.integers(1, most))
            if draw(st.booleans()):
                envelope[f"{axis}_deg"] = rng_
                envelope[f"{axis}_count"] = count
            elif draw(st.booleans()):
                envelope[f"{axis}_count"] = draw(st.integers(1, 10_000))
    d = {"vehicle": vehicle, "envelope": envelope}
    optional = {
        "model": {"sample_time": st.floats(0.0, 1.0, exclude_min=True)},
        "gap": {"metric": st.sampled_from(ENUMS["gap.metric"]),
                "solver": st.sampled_from(ENUMS["gap.solver"]),
                "threshold": st.floats(0.0, 1.0, exclude_min=True, exclude_max=True)},
        "reduction": {"method": st.sampled_from(ENUMS["reduction.method"])},
        "mpc": {"horizon": st.integers(1, 200), "Q": _psd(6, False),
                "P": st.one_of(_psd(6, False), st.just("dare")), "R": _psd(3, True),
                "roll_bounds_deg": _angle_range(*RANGES["mpc.roll_bounds_deg"]),
                "pitch_bounds_deg": _angle_range(*RANGES["mpc.pitch_bounds_deg"])},
        "switching": {"lam": st.floats(0.0, 1.0), "mode": st.sampled_from(ENUMS["switching.mode"]),
                      "hysteresis_deg": st.floats(0.0, 90.0, exclude_max=True)},
    }
    for sec, fields in optional.items():
        if draw(st.booleans()):
            d[sec] = {k: draw(s) for k, s in fields.items() if draw(st.booleans())}
    if d.get("mpc", {}).get("P") == "dare" and "Q" in d["mpc"]:
        d["mpc"]["Q"] = draw(_psd(6, True))  # the DARE needs every angle weighted (docs/config.md)
    return d


@st.composite
def tiny_valid_configs(draw):
    """Strategy: a :func:`valid_configs` draw cut down to a bank that builds in about a second
    (at most 3 operating points, Hamiltonian nu-gap, N <= 10), on a vehicle near the paper's
    (each parameter within a factor 2, sample time 1-20 ms). Wider vehicles are checked by
    validation only (a near-singular inertia builds a bank the reader refuses: see
    ``test_near_singular_inertia_builds_a_loadable_bank``)."""
    d = copy.deepcopy(draw(valid_configs()))
    pts = d["envelope"].get("points_deg")
    d["envelope"] = ({"points_deg": pts[:3]} if pts else
                     {"roll_deg": d["envelope"].get("roll_deg", [-60.0, 60.0]),
                      "roll_count": min(d["envelope"].get("roll_count", 3), 3), "pitch_count": 1})
    factor = st.floats(0.5, 2.0)
    v = base_config("tuned")["vehicle"]
    for key in ("mass", "arm_length", "k_thrust", "k_torque"):
        v[key] *= draw(factor)
    v["inertia"] = [j * draw(factor) for j in v["inertia"]]
    d["vehicle"] = v
    d.setdefault("gap", {})["solver"] = "hamiltonian"
    d.setdefault("model", {})["sample_time"] = draw(st.floats(1e-3, 0.02))
    if "mpc" in d:
        d["mpc"]["horizon"] = min(d["mpc"].get("horizon", 5), 10)
    return d


# ----------------------------------------------------------------------------- checks


def names_field(reported: str, expected: str) -> bool:
    """The reported dotted path is the expected field or an element of it."""
    return reported == expected or reported.startswith((expected + ".", expected + "["))


def check_invalid(case: Case) -> tuple[str, str]:
    """Validation layer: ("rejected" | "wrong field" | "wrong accept" | "crash", detail)."""
    from bankc.compile.config import parse_config
    from bankc.errors import ConfigError

    try:
        parse_config(to_toml(case.config))
    except ConfigError as exc:
        if names_field(exc.path, case.path):
            return "rejected", str(exc)
        return "wrong field", f"expected {case.path}, got {exc}"
    except Exception as exc:  # noqa: BLE001 -- counted, not hidden
        return "crash", f"{type(exc).__name__}: {exc}"
    return "wrong accept", "accepted"


def _cli_verdict(code: int, output: str, expected: str, leftovers: list) -> tuple[str, str]:
    marker = "error: bad config: "
    lines = [ln[len(marker):] for ln in output.splitlines() if ln.startswith(marker)]
    if "Traceback" in output or code not in (0, 2):
        return "crash", f"exit {code}: {output[-400:]}"
    if leftovers:
        return "left a file", f"left {leftovers}"
    if code == 0:
        return "wrong accept", "exit 0"
    if len(lines) != 1 or not names_field(lines[0].split(":", 1)[0], expected):
        return "wrong field", f"expected {expected}, got {output.strip()!r}"
    return "rejected", lines[0]


def check_cli(case: Case, runner) -> tuple[str, str]:
    """``bankc build -c CFG -o OUT`` through typer's CliRunner in this process: exit 2, the
    field in the one error line, nothing in the output folder."""
    from bankc.cli import app

    outcome = check_invalid(case)
    if outcome[0] == "wrong accept":  # the CLI would build a whole bank: count it, skip it
        return outcome
    with tempfile.TemporaryDirectory() as tmp:
        cfg, out = Path(tmp) / "cfg.toml", Path(tmp) / "out"
        cfg.write_text(to_toml(case.config), "utf-8")
        out.mkdir()
        res = runner.invoke(app, ["build", str(cfg), "-o", str(out / "out.h5"), "--jobs", "1",
                                  "--quiet"])
        if res.exception is not None and not isinstance(res.exception, SystemExit):
            return "crash", f"{type(res.exception).__name__}: {res.exception}"
        return _cli_verdict(res.exit_code, res.output, case.path, sorted(os.listdir(out)))


def cli_env() -> dict:
    """Environment of a ``bankc`` subprocess: this tree importable, one BLAS thread."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    return env


#: ``bankc`` as a subprocess (the console script of this tree, whatever is installed).
BANKC = [sys.executable, "-c", "import sys; from bankc.cli import main; sys.argv[0] = 'bankc'; main()"]


def check_subprocess(case: Case, timeout: float = 120.0) -> tuple[str, str]:
    """As :func:`check_cli`, with ``bankc build`` in a fresh process."""
    with tempfile.TemporaryDirectory() as tmp:
        cfg, out = Path(tmp) / "cfg.toml", Path(tmp) / "out"
        cfg.write_text(to_toml(case.config), "utf-8")
        out.mkdir()
        p = subprocess.run([*BANKC, "build", str(cfg), "-o", str(out / "out.h5"), "--jobs", "1",
                            "--quiet"], capture_output=True, text=True, env=cli_env(),
                           timeout=timeout)
        return _cli_verdict(p.returncode, p.stdout + p.stderr, case.path, sorted(os.listdir(out)))


def check_valid(d: dict) -> tuple[str, str]:
    """A valid config passes validation from TOML text and keeps its values:
    ("accepted" | "wrong reject" | "crash" | "altered", detail)."""
    from bankc.compile.config import parse_config
    from bankc.errors import ConfigError

    try:
        cfg = parse_config(to_toml(d))
        again = parse_config(cfg.to_toml())
    except ConfigError as exc:
        return "wrong reject", str(exc)
    except Exception as exc:  # noqa: BLE001
        return "crash", f"{type(exc).__name__}: {exc}"
    v = d["vehicle"]
    kept = (cfg.vehicle.mass == v["mass"] and cfg.vehicle.k_thrust == v["k_thrust"]
            and again.to_toml() == cfg.to_toml()
            and cfg.mpc.horizon == d.get("mpc", {}).get("horizon", 5)
            and cfg.gap.threshold == d.get("gap", {}).get("threshold", 0.2))
    return ("accepted", "") if kept else ("altered", to_toml(d))


# ----------------------------------------------------------------------------- script


def _run(strategy, n: int, seed: int, check):
    """Run ``check`` on n examples of a strategy; returns [(example, (outcome, detail))]."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hseed

    seen = []

    @hseed(seed)
    @settings(max_examples=n, database=None, deadline=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(strategy)
    def body(x):
        seen.append((x, check(x)))

    body()
    return seen


def _table(rows, outcomes, title) -> str:
    kinds = sorted({k for k, _ in rows})
    width = max([len(title)] + [len(k) for k in kinds])
    head = f"{title:<{width}}  {'tried':>6} " + " ".join(f"{o:>13}" for o in outcomes)
    lines = [head, "-" * len(head)]
    for k in kinds + ["total"]:
        c = Counter(o for kk, o in rows if kk == k or k == "total")
        lines.append(f"{k:<{width}}  {sum(c.values()):>6} " + " ".join(f"{c[o]:>13}" for o in outcomes))
    return "\n".join(lines)


def main(argv=None) -> int:
    from typer.testing import CliRunner

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--invalid", type=int, default=10_000, help="invalid configs through the CLI (in process)")
    ap.add_argument("--valid", type=int, default=5_000, help="valid configs through validation")
    ap.add_argument("--subprocess", type=int, default=20, help="invalid configs through a real `bankc build` process")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="200 / 100 / 3")
    a = ap.parse_args(argv)
    if a.quick:
        a.invalid, a.valid, a.subprocess = 200, 100, 3
    t0 = time.perf_counter()
    runner = CliRunner()
    bad = _run(invalid_cases(), a.invalid, a.seed, lambda c: check_cli(c, runner))
    sub = _run(invalid_cases(), a.subprocess, a.seed + 1, check_subprocess)
    good = _run(valid_configs(), a.valid, a.seed + 2, check_valid)
    out_bad = ["rejected", "wrong field", "wrong accept", "left a file", "crash"]
    print(f"bankc build on invalid configs (one mutation of examples/paper.toml or tuned.toml), seed {a.seed}")
    print("rejected = exit 2, the mutated field named in the error line, output folder empty\n")
    print(_table([(c.kind, r[0]) for c, r in bad], out_bad, "mutation (CliRunner)"))
    print()
    print(_table([(c.kind.split()[0], r[0]) for c, r in sub], out_bad, "mutation (subprocess)"))
    print()
    print(_table([("points_deg" if "points_deg" in d["envelope"] else "grid", r[0]) for d, r in good],
                 ["accepted", "wrong reject", "altered", "crash"], "valid config (validation)"))
    failures = [(x, r) for x, r in bad + sub + good if r[0] not in ("rejected", "accepted")]
    for x, (outcome, detail) in failures[:20]:
        print(f"\n{outcome}: {x!r}\n  {detail}")
    print(f"\n{time.perf_counter() - t0:.1f} s")
    print(json.dumps({"invalid": len(bad), "subprocess": len(sub), "valid": len(good),
                      "failures": len(failures)}))
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
