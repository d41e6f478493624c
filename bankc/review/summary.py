"""What a reviewer reads first: :func:`summary` (the ``bankc inspect`` table and ``--json``)."""

from __future__ import annotations

import numpy as np

from bankc import format as fmt
from bankc.review.checks import closed_loop_speed, review
from bankc.review.view import BankView, _deg, _num

__all__ = ["summary"]


#: Provenance attributes shown, in this order (``/provenance@NAME``).
_PROVENANCE = ("bankc_version", "created_utc", "config_sha256", "numpy_version", "h5py_version",
               "hdf5_version")
#: Vehicle figures shown: summary key (SI unit in the name) -> ``/vehicle/NAME``.
_VEHICLE = (("mass_kg", "mass"), ("inertia_kg_m2", "inertia"), ("arm_length_m", "arm_length"),
            ("k_thrust_N_s2_per_rad2", "k_thrust"), ("k_torque_N_m_s2_per_rad2", "k_torque"),
            ("rotor_speed_min_rad_s", "rotor_speed_min"), ("rotor_speed_max_rad_s", "rotor_speed_max"))


def _rotors(values) -> dict:
    """``rotor_positions_m`` (n, 2) and ``rotor_moment_ratios_m`` (n,) of a layout other than
    eq. 3's "+" (none for "+")."""
    if "/vehicle/rotor_positions" not in values:
        return {}
    return {"rotor_positions_m": np.asarray(values["/vehicle/rotor_positions"], dtype=float).tolist(),
            "rotor_moment_ratios_m": np.asarray(values["/vehicle/rotor_moment_ratios"], dtype=float).tolist()}


def summary(view: BankView) -> dict:
    """What a reviewer reads first (the ``bankc inspect`` table; ``--json`` prints it).

    Parameters
    ----------
    view : BankView

    Returns
    -------
    dict
        JSON-serializable. Keys: ``file``, ``format``, ``format_version``, ``content_digest``,
        ``content_digest_algorithm``, ``signature`` (``state``: unsigned, verified or
        unverified, ``key``: the signing key's fingerprint), ``provenance`` (bankc/numpy/h5py/hdf5 versions,
        ``created_utc``, ``config_sha256``), ``vehicle`` (SI units in the key names; the rotors
        of a layout other than "+"),
        ``envelope`` (kind, ranges and axes in deg, ``roll_periodic``), ``sample_time_s``,
        ``M``, ``M_reduced``, ``metric``, ``solver``, ``threshold``, ``method``,
        ``coverage_radius`` (the largest), ``scenarios`` ([inertia scale, mass scale] each),
        ``worst_case_gap`` (per grid point; empty without scenarios), ``pairs_total``,
        ``pairs_computed`` (the rest are pruning bounds), ``horizon``, ``torque_min_Nm``, ``torque_max_Nm``
        (the torque box), ``input_rows`` (number ni of rotor-limit rows on each input),
        ``switching`` (``lam``, ``mode``, ``hysteresis_deg``), ``max_spectral_radius``,
        ``slowest_time_constant_s``, ``controllers`` (one dict per controller: ``index``,
        ``representative``, ``operating_point_deg``, ``size``, ``coverage_radius``,
        ``max_spectral_radius``, ``max_time_constant_s``, ``own_time_constant_s``,
        ``unstable``, ``slow``), ``problems`` (``[key, message]`` pairs, see :func:`review`)
        and ``warnings``.
    """
    v, b = view.values, view.bank
    problems, notes = review(view)
    return {
        "file": view.file,
        **{key: view.root[attr] for key, attr in (
            ("format", fmt.ATTR_FORMAT), ("format_version", fmt.ATTR_VERSION),
            ("content_digest", fmt.ATTR_DIGEST), ("content_digest_algorithm", fmt.ATTR_DIGEST_ALGO))},
        "signature": _signature(view),
        "provenance": {k: v.get(f"/provenance@{k}") for k in _PROVENANCE},
        "vehicle": {**{key: np.asarray(v[f"/vehicle/{name}"], dtype=float).tolist() for key, name in _VEHICLE},
                    **_rotors(v)},
        "envelope": _envelope(view),
        "sample_time_s": float(b.sample_time),
        **_reduction(view),
        **_controllers(view),
        "controllers": _controller_rows(view),
        "problems": [[p.key, p.message] for p in problems],
        "warnings": notes,
    }


def _signature(view: BankView) -> dict:
    sig = view.signature
    if sig is None:
        return {"state": "unknown", "key": None, "text": "not checked"}
    return {"state": sig.state, "key": sig.key, "text": sig.describe()}


def _envelope(view: BankView) -> dict:
    """Kind, ranges and axes of the envelope in deg."""
    b, ops = view.bank, view.operating_points_deg
    return {
        "kind": b.envelope_kind,
        "roll_deg": [float(ops[:, 0].min()), float(ops[:, 0].max())],
        "pitch_deg": [float(ops[:, 1].min()), float(ops[:, 1].max())],
        "roll_values_deg": [float(x) for x in np.rad2deg(b.roll_values)],
        "pitch_values_deg": [float(x) for x in np.rad2deg(b.pitch_values)],
        "roll_periodic": bool(b.roll_periodic),
    }


def _reduction(view: BankView) -> dict:
    """M -> M', the gap the reduction used, the scenarios and how many pairs were solved."""
    v = view.values
    return {
        "M": view.n_points,
        "M_reduced": view.n_controllers,
        "metric": view.metric,
        "solver": str(v["/gap@solver"]),
        "threshold": view.threshold,
        "method": str(v["/reduction@method"]),
        "coverage_radius": float(np.max(v["/reduction/coverage_radius"])),
        "scenarios": view.scenarios.tolist(),
        "worst_case_gap": [float(x) for x in v.get("/reduction/worst_case_gap", [])],
        "pairs_total": view.n_model_pairs,
        "pairs_computed": view.n_pairs_computed,
    }


def _controllers(view: BankView) -> dict:
    """The QP's horizon and input limits, the switching rule and the worst closed-loop health."""
    v, b = view.values, view.bank
    return {
        "horizon": int(b.horizon),
        "torque_min_Nm": [float(x) for x in b.u_min],
        "torque_max_Nm": [float(x) for x in b.u_max],
        "input_rows": int(np.shape(v.get("/controllers/input_rows", np.empty((0, 3))))[0]),
        "switching": {"lam": float(b.lam), "mode": b.mode,
                      "hysteresis_deg": float(np.rad2deg(b.hysteresis))},
        "max_spectral_radius": _num(np.nanmax(v["/controllers/health_spectral_radius"])),
        "slowest_time_constant_s": _num(np.nanmax(v["/controllers/health_time_constant"])),
    }


def _controller_rows(view: BankView) -> list[dict]:
    """One row per controller: representative, points served, coverage radius, health."""
    v, b = view.values, view.bank
    rho, tau = v["/controllers/health_spectral_radius"], v["/controllers/health_time_constant"]
    own = v["/controllers/health_own_time_constant"]
    radius = v["/reduction/coverage_radius"]
    rows = []
    for c in range(view.n_controllers):
        rep = int(b.representatives[c])
        rmax, tmax, unstable, slow = closed_loop_speed(rho[c], tau[c])
        rows.append({
            "index": c,
            "representative": rep,
            "operating_point_deg": _deg(b.operating_points[rep]),
            "size": int(np.count_nonzero(b.assignment == c)),
            "coverage_radius": float(radius[c]),
            "max_spectral_radius": _num(rmax),
            "max_time_constant_s": _num(tmax),
            "own_time_constant_s": _num(own[c]),
            "unstable": unstable,
            "slow": slow,
        })
    return rows
