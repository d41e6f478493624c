"""The two passes of :func:`bankc.compile.config.parse_config`: the structure, then one
function per table.

1. :func:`check_schema`: the parsed TOML against ``schemas/build-config.schema.json``
   (JSON Schema 2020-12, the ``jsonschema`` package): known keys, types, enums.
2. :func:`build_config`: the semantics of each table (ranges, finiteness, matrix
   properties, cross-field rules such as "the rotors must hover"), with the field checks of
   :mod:`bankc.compile.config_checks`, into the dataclasses of :mod:`bankc.compile.config_types`.

Every failure is a :class:`bankc.errors.ConfigError` naming the dotted field path.
Defaults are filled in here.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from importlib import resources

import numpy as np

from bankc.compile import config_checks as checks
from bankc.compile.config_types import (
    BuildConfig,
    EnvelopeConfig,
    GapConfig,
    MpcConfig,
    ReductionConfig,
    SwitchingConfig,
    UncertaintyConfig,
    VehicleConfig,
)
from bankc.errors import ConfigError
from bankc.format import LAM_RANGE, MIN_GRID_SPACING, SWITCHING_MODES
from bankc.quadrotor import LAYOUTS, layout_geometry

__all__ = ["check_schema", "build_config", "config_schema"]


def build_config(d: dict, source: str) -> BuildConfig:
    """The :class:`BuildConfig` of a config that passed :func:`check_schema`.

    Tables are checked in the order vehicle, envelope, model, gap, uncertainty, mpc,
    switching, reduction: the first failure is the one reported.
    """
    vehicle = _vehicle(d["vehicle"])
    envelope = _envelope(d["envelope"])
    ts = _sample_time(d.get("model", {}))
    gap = _gap(d.get("gap", {}))
    uncertainty = _uncertainty(d["uncertainty"], vehicle) if "uncertainty" in d else None
    mpc = _mpc(d.get("mpc", {}))
    switching = _switching(d.get("switching", {}))
    return BuildConfig(
        vehicle=vehicle,
        envelope=envelope,
        sample_time=ts,
        gap=gap,
        reduction=_reduction(d.get("reduction", {}), envelope),
        mpc=mpc,
        switching=switching,
        uncertainty=uncertainty,
        source=source,
    )


def _vehicle(v: dict) -> VehicleConfig:
    """[vehicle]: mass, inertia (SPD), rotors, torque limits; the rotors must hover."""
    inertia = checks.matrix("vehicle.inertia", v["inertia"], 3)
    checks.psd("vehicle.inertia", inertia, strict=True)
    wmin = checks.finite("vehicle.rotor_speed_min", v.get("rotor_speed_min", 0.0))
    wmax = checks.positive("vehicle.rotor_speed_max", v.get("rotor_speed_max", 700.0))
    if wmin < 0:
        raise ConfigError("vehicle.rotor_speed_min", f"must be >= 0 rad/s, got {wmin!r}")
    tb = v.get("torque_bounds")
    if tb is not None:
        tb = np.array([checks.positive(f"vehicle.torque_bounds[{i}]", x) for i, x in enumerate(tb)])
    kind = v.get("torque_limits", "mixer" if tb is None else "box")
    if tb is not None and kind == "mixer":
        raise ConfigError(
            "vehicle.torque_limits",
            '"mixer" derives the torque limits from the rotors and cannot be combined with '
            'explicit vehicle.torque_bounds; use "box" or drop torque_bounds')
    kT = checks.positive("vehicle.k_thrust", v["k_thrust"])
    layout, positions, km, arm, kQ = _rotor_layout(v, kT)
    vehicle = VehicleConfig(
        mass=checks.positive("vehicle.mass", v["mass"]),
        inertia=inertia,
        arm_length=arm,
        k_thrust=kT,
        k_torque=kQ,
        rotor_speed_min=wmin,
        rotor_speed_max=wmax,
        torque_bounds=tb,
        torque_limits_kind=kind,
        layout=layout,
        rotor_positions=positions,
        rotor_moment_ratios=km,
    )
    # the rotor rows are in every bank: the rotors must hover
    h = vehicle.hover_rotor_speed_sq
    if not wmin**2 < h < wmax**2:
        raise ConfigError(
            "vehicle.rotor_speed_min" if h <= wmin**2 else "vehicle.rotor_speed_max",
            f"the rotors cannot hover: hover speed {math.sqrt(h):.1f} rad/s must lie strictly "
            f"between rotor_speed_min {wmin:g} and rotor_speed_max {wmax:g} rad/s",
        )
    if positions is not None:
        t_lo, t_hi = vehicle.rotors.thrust_range
        if not t_lo < vehicle.hover_thrust < t_hi:  # False for NaN: no zero torque at any thrust
            raise ConfigError(
                "vehicle.rotors",
                f"the rotors cannot hover without torque: m g = {vehicle.hover_thrust:.6g} N must lie "
                f"strictly inside the thrusts at which they make zero torque, {t_lo:.6g}..{t_hi:.6g} N")
    return vehicle


#: Most rotors ``vehicle.rotors`` may list (the polytope has up to C(n, 3) = 56 face pairs).
MAX_ROTORS = 8  # bankc.runtime.checks.CAPS["rotors"]


def _rotor_layout(v: dict, k_thrust: float):
    """``vehicle.layout`` (a preset, default "plus") or ``vehicle.rotors`` (explicit, not
    both): (layout, positions (n, 2) m or None, km (n,) m or None, arm length m, kQ)."""
    rotors = v.get("rotors")
    if rotors is None:
        layout = v.get("layout", "plus")
        checks.enum("vehicle.layout", layout, tuple(LAYOUTS))
        for key in ("arm_length", "k_torque"):
            if key not in v:
                raise ConfigError(f"vehicle.{key}", f"required key is missing (layout {layout!r})")
        arm = checks.positive("vehicle.arm_length", v["arm_length"])
        kQ = checks.positive("vehicle.k_torque", v["k_torque"])
        geometry = layout_geometry(layout, arm, k_thrust, kQ)
        positions, km = geometry if geometry is not None else (None, None)
        return layout, positions, km, arm, kQ
    for key in ("layout", "arm_length", "k_torque"):
        if key in v:
            raise ConfigError(f"vehicle.{key}", "give either vehicle.rotors (positions and moment ratios "
                              "of every rotor) or vehicle.layout with arm_length and k_torque, not both")
    if not 4 <= len(rotors) <= MAX_ROTORS:
        raise ConfigError("vehicle.rotors", f"must list 4..{MAX_ROTORS} rotors, got {len(rotors)}")
    positions = np.array([[checks.finite(f"vehicle.rotors[{i}].px", r["px"]),
                           checks.finite(f"vehicle.rotors[{i}].py", r["py"])] for i, r in enumerate(rotors)])
    km = np.array([checks.finite(f"vehicle.rotors[{i}].km", r["km"]) for i, r in enumerate(rotors)])
    for i, (p, k) in enumerate(zip(positions, km)):
        if not 0.0 < math.hypot(*p) <= 10.0:
            raise ConfigError(f"vehicle.rotors[{i}].px", f"the rotor must lie 0 < hypot(px, py) <= 10 m from the "
                              f"centre of mass, got {math.hypot(*p):g} m")
        if not abs(k) <= 1.0:
            raise ConfigError(f"vehicle.rotors[{i}].km", f"must lie in [-1, 1] m, got {k!r}")
    M = np.vstack([np.ones(len(km)), -positions[:, 1], positions[:, 0], km])
    rank = int(np.linalg.matrix_rank(M / np.maximum(np.abs(M).max(axis=1, keepdims=True), 1e-300), tol=1e-9))
    if rank < 4:
        raise ConfigError("vehicle.rotors", f"the rotors cannot make every thrust and torque: the mixer "
                          f"[1, -py, px, km] of the rotors has rank {rank}, not 4")
    arm = float(np.hypot(positions[:, 0], positions[:, 1]).max())
    kQ = float(k_thrust * np.abs(km).max())
    if not kQ > 0:
        raise ConfigError("vehicle.rotors", "some rotor's km must be non-zero")
    return "rotors", positions, km, arm, kQ


def _envelope(e: dict) -> EnvelopeConfig:
    """[envelope]: a list of points, or a roll x pitch grid (not both)."""
    if "points_deg" in e:
        grid_keys = sorted(set(e) & {"roll_deg", "roll_count", "pitch_deg", "pitch_count"})
        if grid_keys:
            raise ConfigError(f"envelope.{grid_keys[0]}", "give either points_deg or a grid, not both")
        return _envelope_points(e["points_deg"])
    envelope = EnvelopeConfig(
        roll_deg=checks.closed_range("envelope.roll_deg", e.get("roll_deg", [-60.0, 60.0]), -180.0, 180.0),
        roll_count=checks.count("envelope.roll_count", e.get("roll_count", 10)),
        pitch_deg=checks.operating_pitch_range("envelope.pitch_deg", e.get("pitch_deg", [-60.0, 60.0])),
        pitch_count=checks.count("envelope.pitch_count", e.get("pitch_count", 10)),
    )
    for axis, values in zip(("roll", "pitch"), envelope.axes_deg()):
        lo, hi = getattr(envelope, f"{axis}_deg")
        if getattr(envelope, f"{axis}_count") > 1 and lo == hi:
            raise ConfigError(f"envelope.{axis}_deg", f"a range of zero width needs {axis}_count = 1")
        step = float(np.min(np.diff(np.deg2rad(values)))) if values.size > 1 else math.inf
        if step < MIN_GRID_SPACING:
            raise ConfigError(f"envelope.{axis}_count", f"the grid values would lie {step:.3g} rad apart; a bank's "
                              f"grid needs at least {MIN_GRID_SPACING:g} rad: fewer points or a wider range")
    return envelope


def _envelope_points(points: list) -> EnvelopeConfig:
    """envelope.points_deg: distinct [roll, pitch] in (-180, 180] x [-89, 89] degrees."""
    pts = []
    for i, (r, p) in enumerate(points):
        r = checks.finite(f"envelope.points_deg[{i}][0]", r)
        p = checks.operating_pitch(f"envelope.points_deg[{i}][1]", p)
        if not -180.0 < r <= 180.0:
            raise ConfigError(f"envelope.points_deg[{i}][0]", f"roll must lie in (-180, 180] degrees, got {r:g}")
        pts.append((r, p))
    if len(set(pts)) != len(pts):
        raise ConfigError("envelope.points_deg", "operating points must be distinct")
    return EnvelopeConfig(points_deg=np.array(pts, dtype=float))


def _sample_time(model: dict) -> float:
    """[model]: the sample time Ts in (0, 1] s."""
    ts = checks.positive("model.sample_time", model.get("sample_time", 0.004))
    if ts > 1.0:
        raise ConfigError("model.sample_time", f"must lie in (0, 1] s, got {ts!r}")
    return ts


def _gap(g: dict) -> GapConfig:
    """[gap]: metric and solver (enums checked by the schema), threshold, pruning."""
    return GapConfig(
        metric=g.get("metric", "nugap"),
        solver=g.get("solver", "sdp"),
        threshold=checks.open_unit("gap.threshold", g.get("threshold", 0.2)),
        prune=g.get("prune", False),
        pivots=checks.pivots("gap.pivots", g.get("pivots", 0)),
    )


def _mpc(m: dict) -> MpcConfig:
    """[mpc]: horizon, weights Q (PSD), R (PD), P (PSD or "dare"), state bounds, yaw weight."""
    horizon = m.get("horizon", 5)
    if isinstance(horizon, bool) or not isinstance(horizon, int) or not 1 <= horizon <= 200:
        raise ConfigError("mpc.horizon", f"must be an integer in [1, 200], got {horizon!r}")
    Q = checks.matrix("mpc.Q", m.get("Q", [10.0, 10, 10, 150, 150, 150]), 6)
    checks.psd("mpc.Q", Q, strict=False)
    R = checks.matrix("mpc.R", m.get("R", [1.0, 1, 1]), 3)
    checks.psd("mpc.R", R, strict=True)
    P = m.get("P", [10.0, 10, 10, 150, 150, 150])
    if not (isinstance(P, str) and P == "dare"):
        P = checks.matrix("mpc.P", P, 6)
        checks.psd("mpc.P", P, strict=False)
    rb = m.get("roll_bounds_deg")
    pb = m.get("pitch_bounds_deg")
    yw = checks.finite("mpc.yaw_weight", m.get("yaw_weight", 1.0))
    if not 0.0 < yw <= 1.0:
        raise ConfigError("mpc.yaw_weight", f"must lie in (0, 1] (1 = the weights as written), got {yw!r}")
    if isinstance(P, str):
        _dare_detectable(Q, yw)
    blocks = m.get("move_blocks")
    if blocks is not None:
        if (not isinstance(blocks, list) or not blocks
                or any(isinstance(b, bool) or not isinstance(b, int) or b < 1 for b in blocks)
                or sum(blocks) != horizon):
            raise ConfigError("mpc.move_blocks", "must be a list of integers >= 1 adding up to "
                              f"mpc.horizon = {horizon}, got {blocks!r}")
        blocks = tuple(blocks)
    return MpcConfig(
        horizon=horizon,
        Q=Q,
        R=R,
        P=P,
        roll_bounds_deg=None if rb is None else checks.closed_range("mpc.roll_bounds_deg", rb, -180.0, 180.0),
        pitch_bounds_deg=None if pb is None else checks.pitch_range("mpc.pitch_bounds_deg", pb),
        yaw_weight=yw,
        move_blocks=blocks,
    )


def _dare_detectable(Q: np.ndarray, yaw_weight: float) -> None:
    """P = "dare" needs a weight on every attitude angle. The models of eq. 5 at rest have
    A_c = [[0, H(eta)], [0, 0]] with H invertible: every mode is an integrator whose
    eigenvectors are the pure angle errors [v; 0], so (Q^1/2, A) is detectable, and the DARE
    has a stabilizing solution, exactly when the angle block Q[0:3, 0:3] (yaw weighted) is
    positive definite (to a relative 1e-12, as :func:`config_checks.psd`)."""
    w = np.array([1.0, 1.0, yaw_weight])
    block = Q[:3, :3] * np.outer(w, w)
    eig = np.linalg.eigvalsh(0.5 * (block + block.T))
    if eig.min() <= 1e-12 * max(np.abs(np.linalg.eigvalsh(Q)).max(), np.finfo(float).tiny):
        raise ConfigError("mpc.Q", 'with mpc.P = "dare" the angle block Q[0:3, 0:3] (yaw weighted) must be '
                          "positive definite: an unweighted angle is an undetectable integrator and the DARE "
                          f"has no stabilizing solution; smallest eigenvalue {eig.min():.6g}")


def _switching(s: dict) -> SwitchingConfig:
    """[switching]: lambda in [0, 1], mode, hysteresis in [0, 90) degrees."""
    lam = checks.finite("switching.lam", s.get("lam", 0.5))
    if not LAM_RANGE[0] <= lam <= LAM_RANGE[1]:
        raise ConfigError("switching.lam", f"must lie in [0, 1], got {lam!r}")
    hyst = checks.finite("switching.hysteresis_deg", s.get("hysteresis_deg", 0.0))
    if not 0.0 <= hyst < 90.0:
        raise ConfigError("switching.hysteresis_deg", f"must lie in [0, 90) degrees, got {hyst!r}")
    mode = s.get("mode", "models")
    if mode not in SWITCHING_MODES:
        raise ConfigError("switching.mode", f"must be one of {', '.join(SWITCHING_MODES)}, got {mode!r}")
    return SwitchingConfig(lam=lam, mode=mode, hysteresis_deg=hyst)


def _reduction(r: dict, envelope: EnvelopeConfig) -> ReductionConfig:
    """[reduction]: method, time limit, pinned points (operating points of the envelope),
    distance cap and slowdown factor."""
    pinned = []
    for i, pair in enumerate(r.get("pinned_deg", [])):
        rp = (checks.finite(f"reduction.pinned_deg[{i}][0]", pair[0]), checks.finite(f"reduction.pinned_deg[{i}][1]", pair[1]))
        if not _is_operating_point(envelope, rp):
            raise ConfigError(f"reduction.pinned_deg[{i}]", f"({rp[0]:g}, {rp[1]:g}) deg is not an operating "
                              "point of the envelope (a grid node or a listed point)")
        pinned.append(rp)
    if len(set(pinned)) != len(pinned):
        raise ConfigError("reduction.pinned_deg", "pinned points must be distinct")
    cap = checks.finite("reduction.max_distance_deg", r.get("max_distance_deg", 0.0))
    if not 0.0 <= cap <= 360.0:
        raise ConfigError("reduction.max_distance_deg", f"must lie in [0, 360] degrees (0 = no cap), got {cap!r}")
    slow = checks.finite("reduction.max_slowdown", r.get("max_slowdown", 0.0))
    if slow != 0.0 and not 1.0 <= slow <= 1e6:
        raise ConfigError("reduction.max_slowdown", f"must be 0 (off) or lie in [1, 1e6], got {slow!r}")
    return ReductionConfig(method=r.get("method", "exact"),
                           time_limit_s=checks.time_limit("reduction.time_limit_s", r.get("time_limit_s", 0.0)),
                           pinned_deg=tuple(pinned), max_distance_deg=cap, max_slowdown=slow)


def _is_operating_point(e: EnvelopeConfig, rp: tuple, tol: float = 1e-9) -> bool:
    """Whether (roll, pitch) in deg is a node of the envelope, without building a grid."""
    def on(values, v):
        return bool(np.any(np.abs(np.asarray(values) - v) <= tol * max(1.0, abs(v))))
    if e.points_deg is not None:
        return bool(np.any(np.all(np.abs(np.asarray(e.points_deg) - np.array(rp)) <= tol * max(1.0, *map(abs, rp)), axis=1)))
    roll, pitch = e.axes_deg()
    return on(roll, rp[0]) and on(pitch, rp[1])


def _uncertainty(u: dict, vehicle: VehicleConfig) -> UncertaintyConfig:
    """[uncertainty]: scale ranges in (0, 100], counts >= 1; every mass scenario must hover."""
    out = {}
    for name in ("inertia", "mass"):
        lo, hi = checks.closed_range(f"uncertainty.{name}_scale", u.get(f"{name}_scale", [1.0, 1.0]), 0.0, 100.0,
                        lo_open=True, what="(scale factor)")
        n = checks.count(f"uncertainty.{name}_count", u.get(f"{name}_count", 1))
        if n > 1 and lo == hi:
            raise ConfigError(f"uncertainty.{name}_scale", f"a range of zero width needs {name}_count = 1")
        out[f"{name}_scale"], out[f"{name}_count"] = (lo, hi), n
    cfg = UncertaintyConfig(**out)
    if cfg.n_scenarios > 1000:
        raise ConfigError("uncertainty", f"inertia_count * mass_count must be <= 1000, got {cfg.n_scenarios}")
    # the rotor rows are in every bank: every mass must hover
    w2lo, w2hi = vehicle.rotor_speed_min**2, vehicle.rotor_speed_max**2
    for sm in (cfg.mass_scale[0], cfg.mass_scale[1]):
        h = replace(vehicle, mass=vehicle.mass * sm).hover_rotor_speed_sq
        if not w2lo < h < w2hi:
            raise ConfigError(
                "uncertainty.mass_scale",
                f"at mass scale {sm:g} the rotors cannot hover: hover speed {math.sqrt(h):.1f} rad/s "
                f"must lie strictly between {vehicle.rotor_speed_min:g} and "
                f"{vehicle.rotor_speed_max:g} rad/s")
    return cfg


def config_schema() -> dict:
    """The JSON Schema of the build config (``schemas/build-config.schema.json``)."""
    text = resources.files("bankc.data").joinpath("build-config.schema.json").read_text("utf-8")
    return json.loads(text)


def check_schema(data: dict) -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(config_schema())
    errors = sorted(validator.iter_errors(data), key=lambda e: (len(e.path), list(map(str, e.path))))
    if not errors:
        return
    err = errors[0]
    path = ".".join(str(p) for p in err.absolute_path)
    if err.validator == "additionalProperties":
        allowed = sorted(err.schema.get("properties", {}))
        extra = sorted(set(err.instance) - set(allowed)) if isinstance(err.instance, dict) else []
        where = f"{path}." if path else ""
        raise ConfigError(
            f"{where}{extra[0]}" if extra else path,
            f"unknown key; allowed keys here: {', '.join(allowed)}",
        )
    if err.validator == "required":
        missing = err.message.split("'")[1] if "'" in err.message else err.message
        raise ConfigError(f"{path}.{missing}" if path else missing, "required key is missing")
    if err.validator == "enum":
        raise ConfigError(path, f"must be one of {', '.join(map(str, err.validator_value))}, got {_shown(err.instance)}")
    if err.validator in ("type", "oneOf", "$ref"):
        raise ConfigError(path, f"wrong type: got {_shown(err.instance)}; expected {_expect(err.schema)}")
    raise ConfigError(path, err.message)


def _shown(value, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters: a message stays one short line."""
    text = repr(value) if not isinstance(value, (list, dict)) or len(value) < 100 else (
        f"a {type(value).__name__} of {len(value)} items")
    return text if len(text) <= limit else text[:limit] + "..."


def _expect(schema: dict) -> str:
    if "description" in schema and "type" not in schema:
        return schema["description"]
    t = schema.get("type")
    if t == "integer":
        return "an integer"
    if t == "number":
        return "a number"
    if t == "array":
        n = schema.get("minItems"), schema.get("maxItems")
        return f"a list of {n[0]} numbers" if n[0] == n[1] and n[0] else "a list"
    if "$ref" in schema:
        name = schema["$ref"].rsplit("/", 1)[-1]
        return {
            "number": "a number",
            "diag_or_matrix": "a diagonal (list of numbers) or a square matrix (list of lists)",
            "range_deg": "[min, max] in degrees",
        }.get(name, name)
    return "a value of the documented form"


