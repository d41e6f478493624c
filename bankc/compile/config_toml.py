"""The build config out: :meth:`bankc.compile.config.BuildConfig.to_toml`, the canonical TOML
text stored in every bank (``/provenance/config_toml``, hashed into its content digest).

Stable key order, floats as ``repr`` (they read back to the same value), diagonal matrices
as their diagonal: the same config always gives the same bytes.
"""

from __future__ import annotations

import json

import numpy as np

__all__ = ["config_tables", "dump_toml"]


def config_tables(cfg) -> dict:
    """The complete config ``cfg`` (a :class:`~bankc.compile.config.BuildConfig`, defaults
    filled in) as plain TOML-able data: ``{table: {key: value}}``."""
    v, e, g, m, s = cfg.vehicle, cfg.envelope, cfg.gap, cfg.mpc, cfg.switching
    vehicle = {
        "mass": v.mass,
        "inertia": _matrix_out(v.inertia),
        "arm_length": v.arm_length,
        "k_thrust": v.k_thrust,
        "k_torque": v.k_torque,
        "rotor_speed_min": v.rotor_speed_min,
        "rotor_speed_max": v.rotor_speed_max,
    }
    if v.layout == "rotors":  # explicit rotors replace the arm length and kQ
        del vehicle["arm_length"], vehicle["k_torque"]
        vehicle["rotors"] = [{"px": float(p[0]), "py": float(p[1]), "km": float(k)}
                             for p, k in zip(v.rotor_positions, v.rotor_moment_ratios)]
    elif v.layout != "plus":  # only when set: the canonical text of "+" configs is unchanged
        vehicle["layout"] = v.layout
    if v.torque_bounds is not None:
        vehicle["torque_bounds"] = [float(t) for t in v.torque_bounds]
    vehicle["torque_limits"] = v.torque_limits_kind
    if e.points_deg is not None:
        envelope = {"points_deg": [[float(a), float(b)] for a, b in e.points_deg]}
    else:
        envelope = {
            "roll_deg": [float(x) for x in e.roll_deg],
            "roll_count": e.roll_count,
            "pitch_deg": [float(x) for x in e.pitch_deg],
            "pitch_count": e.pitch_count,
        }
    mpc = {
        "horizon": m.horizon,
        "Q": _matrix_out(m.Q),
        "P": m.P if isinstance(m.P, str) else _matrix_out(m.P),
        "R": _matrix_out(m.R),
    }
    if m.roll_bounds_deg is not None:
        mpc["roll_bounds_deg"] = [float(x) for x in m.roll_bounds_deg]
    if m.pitch_bounds_deg is not None:
        mpc["pitch_bounds_deg"] = [float(x) for x in m.pitch_bounds_deg]
    mpc["yaw_weight"] = m.yaw_weight
    if m.move_blocks is not None:  # only when set: the canonical text of older configs is unchanged
        mpc["move_blocks"] = [int(b) for b in m.move_blocks]
    r = cfg.reduction
    reduction = {"method": r.method, "time_limit_s": r.time_limit_s,
                 "pinned_deg": [[float(a), float(b)] for a, b in r.pinned_deg],
                 "max_distance_deg": r.max_distance_deg, "max_slowdown": r.max_slowdown}
    out = {
        "vehicle": vehicle,
        "envelope": envelope,
        "model": {"sample_time": cfg.sample_time},
        "gap": {"metric": g.metric, "solver": g.solver, "threshold": g.threshold,
                "prune": g.prune, "pivots": g.pivots},
        "reduction": reduction,
        "mpc": mpc,
        "switching": {"lam": s.lam, "mode": s.mode, "hysteresis_deg": s.hysteresis_deg},
    }
    if cfg.uncertainty is not None:
        u = cfg.uncertainty
        out["uncertainty"] = {
            "inertia_scale": [float(x) for x in u.inertia_scale], "inertia_count": u.inertia_count,
            "mass_scale": [float(x) for x in u.mass_scale], "mass_count": u.mass_count,
        }
    return out


def _matrix_out(mat: np.ndarray):
    mat = np.asarray(mat, dtype=float)
    if np.count_nonzero(mat - np.diag(np.diag(mat))) == 0:
        return [float(x) for x in np.diag(mat)]
    return [[float(x) for x in row] for row in mat]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (one rotor of vehicle.rotors)
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dump_toml(data: dict) -> str:
    """TOML text of ``{table: {key: value}}`` (one level of tables, values as :func:`_toml_value`)."""
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)
