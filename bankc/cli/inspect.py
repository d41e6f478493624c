"""``bankc inspect`` (review one bank) and ``bankc diff`` (compare two banks).

The logic lives in :mod:`bankc.review`; this module parses options, calls it and prints
(text, or ``--json``), mapping its errors onto exit codes.
Exit codes: 0 ok; 1 a numerical failure (``--pair`` could not compute the gap), or
``diff --check`` found the banks different; 2 bad input: a missing, corrupt or foreign bank, a failed ``--validate``, a bad option.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional, Tuple

import typer

from bankc.cli._app import app
from bankc.compile.margins import REFINE
from bankc.format import REBUILD_GAP_TOL, REBUILD_RTOL


def _fail(message: str, code: int = 2):
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _warn(line: str) -> None:
    typer.secho(f"  WARNING  {line}", fg=typer.colors.YELLOW, bold=True)


def _problem(line: str) -> None:
    typer.secho(f"  PROBLEM  {line}", fg=typer.colors.RED, bold=True)


def _pt(p) -> str:
    return f"roll {p[0]:6.1f}, pitch {p[1]:6.1f} deg"


def _tau(x) -> str:
    return "inf" if x is None else f"{x:.4g}"


def _summary_text(s: dict) -> None:
    lines = _bank_lines(s)
    if len(s["scenarios"]) > 1:
        sc = ", ".join(f"J x{a:g} m x{b:g}" for a, b in s["scenarios"])
        lines.append(f"scenarios   {len(s['scenarios'])} per grid point: {sc}")
        lines += _worst_case_grid(s)
    lines += _controller_lines(s["controllers"])
    typer.echo("\n".join(lines))
    if s["problems"] or s["warnings"]:
        typer.echo("")
    for key, msg in s["problems"]:
        _problem(f"[{key}] {msg}" if key else msg)
    for w in s["warnings"]:
        _warn(w)


def _inertia(J: list) -> str:
    diag = all(J[i][j] == 0.0 for i in range(3) for j in range(3) if i != j)
    if diag:
        return f"diag [{', '.join(f'{J[i][i]:g}' for i in range(3))}]"
    return str([[round(x, 6) for x in row] for row in J])


def _bank_lines(s: dict) -> list:
    """Provenance, vehicle, envelope, gap, reduction, limits and switching: one line each."""
    pv, ve, env = s["provenance"], s["vehicle"], s["envelope"]
    if env["kind"] == "grid":
        shape = f"grid {len(env['roll_values_deg'])} x {len(env['pitch_values_deg'])}"
    else:
        shape = f"list of {s['M']} points"
    wrap = ", roll periodic" if env["roll_periodic"] else ""
    margin = s["threshold"] - s["coverage_radius"]
    return [
        f"bank        {s['file']}",
        f"format      {s['format']} {s['format_version']}   digest {s['content_digest']} "
        f"({s['content_digest_algorithm']})",
        f"signature   {s['signature']['text']}",
        f"built       {pv['created_utc']} by bankc {pv['bankc_version']} (numpy {pv['numpy_version']}, "
        f"h5py {pv['h5py_version']}, HDF5 {pv['hdf5_version']})",
        f"config      sha256 {pv['config_sha256']}",
        f"vehicle     mass {ve['mass_kg']:g} kg, inertia {_inertia(ve['inertia_kg_m2'])} kg*m^2, arm "
        f"{ve['arm_length_m']:g} m, kT {ve['k_thrust_N_s2_per_rad2']:g} N*s^2/rad^2, kQ "
        f"{ve['k_torque_N_m_s2_per_rad2']:g} N*m*s^2/rad^2, rotor "
        f"{ve['rotor_speed_min_rad_s']:g}..{ve['rotor_speed_max_rad_s']:g} rad/s"
        + (f", {len(ve['rotor_positions_m'])} rotors (layout of /vehicle/rotor_positions)"
           if "rotor_positions_m" in ve else ', "+" rotors of eq. 3'),
        f"envelope    {shape}: roll {env['roll_deg'][0]:.1f}..{env['roll_deg'][1]:.1f} deg, "
        f"pitch {env['pitch_deg'][0]:.1f}..{env['pitch_deg'][1]:.1f} deg{wrap}",
        f"sample time {s['sample_time_s']:g} s ({1.0 / s['sample_time_s']:.4g} Hz), horizon N = {s['horizon']}",
        f"models      M = {s['M']} -> M' = {s['M_reduced']}  (reduction {s['method']})",
        f"gap         {s['metric']} ({s['solver']} solver), threshold {s['threshold']:g}, coverage radius "
        f"{s['coverage_radius']:.4f} (margin {margin:.4f})",
        f"pairs       {s['pairs_computed']} of {s['pairs_total']} solved"
        + ("" if s["pairs_computed"] == s["pairs_total"] else
           " (the rest pruned: triangle-inequality bounds >= threshold)"),
        "torque      box [" + ", ".join(f"{lo:.4g}..{hi:.4g}" for lo, hi in zip(s["torque_min_Nm"], s["torque_max_Nm"]))
        + "] N*m" + (f" and {s['input_rows']} rotor-limit rows on each input" if s["input_rows"] else ""),
        f"switching   lambda {s['switching']['lam']:g}, mode {s['switching']['mode']}, hysteresis "
        f"{s['switching']['hysteresis_deg']:g} deg",
    ]


def _controller_lines(rows: list) -> list:
    lines = [
        "",
        "controllers (health over the grid models each one serves; rho: closed-loop spectral radius,",
        "             tau: slowest time constant)",
        "  ctl   rep   roll  pitch  points  radius    rho max    tau max s  tau own s",
    ]
    for c in rows:
        flag = "UNSTABLE" if c["unstable"] else ("slow" if c["slow"] else "")
        rho = "n/a" if c["max_spectral_radius"] is None else f"{c['max_spectral_radius']:.6f}"
        lines.append(
            f"  {c['index']:3d}  {c['representative']:4d}  {c['operating_point_deg'][0]:5.1f}  "
            f"{c['operating_point_deg'][1]:5.1f}  {c['size']:6d}  {c['coverage_radius']:.4f}  {rho:>9}  "
            f"{_tau(c['max_time_constant_s']):>10}  {_tau(c['own_time_constant_s']):>9}  {flag}")
    return lines


def _worst_case_grid(s: dict) -> list:
    """The worst-case gap of every grid point over its scenarios: a roll x pitch table."""
    wc, env = s["worst_case_gap"], s["envelope"]
    lines = [f"worst case  max {max(wc):.4f} over the scenarios of each grid point (threshold {s['threshold']:g})"]
    if env["kind"] != "grid" or len(env["pitch_values_deg"]) > 16:
        return lines
    pv, rv = env["pitch_values_deg"], env["roll_values_deg"]
    lines.append("  roll\\pitch " + " ".join(f"{p:6.1f}" for p in pv))
    for i, r in enumerate(rv):
        row = wc[i * len(pv):(i + 1) * len(pv)]
        lines.append(f"  {r:10.1f} " + " ".join(f"{x:6.3f}" for x in row))
    return lines


def _pair_text(p: dict) -> None:
    typer.echo(f"pair ({p['metric']}, {p['solver']} solver, recomputed from the grid models)")
    for tag, q in zip("AB", p["points"]):
        typer.echo(f"  {tag}  requested {_pt(q['requested_deg'])} -> grid point {q['index']} "
                   f"({_pt(q['operating_point_deg'])}), controller {q['controller']}")
        if not q["inside_envelope"]:
            typer.echo(f"     note: {_pt(q['requested_deg'])} lies outside the envelope; the nearest "
                       "operating point stands in for it, as in flight")
    side = "below" if p["below_threshold"] else "at or above"
    typer.echo(f"  gap             {p['gap']:.6f}   ({side} threshold {p['threshold']:g}; bank matrix "
               f"{p['stored_gap']:.6f})")
    if p["peak_frequency_rad_per_sample"] is None:
        typer.echo("  peak frequency  n/a")
    else:
        typer.echo(f"  peak frequency  {p['peak_frequency_rad_per_sample']:.6g} rad/sample "
                   f"= {p['peak_frequency_hz']:.6g} Hz")
    typer.echo(f"  same controller {'yes' if p['same_controller'] else 'no'}")


def _near_text(rows: list, threshold: float) -> None:
    typer.echo(f"{len(rows)} cross-cluster pairs closest to the threshold {threshold:g}")
    typer.echo("     gap    margin   point i (ctl)                          point j (ctl)")
    for r in rows:
        (pi, pj), (ci, cj) = r["operating_points_deg"], r["controllers"]
        star = ["*" if x else " " for x in r["representatives"]]
        typer.echo(f"  {r['gap']:.4f}  {r['margin']:+.4f}   {_pt(pi)} ({ci:2d}){star[0]}   "
                   f"{_pt(pj)} ({cj:2d}){star[1]}")
    if any(any(r["representatives"]) for r in rows):
        typer.echo("  (* the point is its controller's representative)")


@app.command("inspect")
def inspect_command(
    bank: Path = typer.Argument(..., help="Bank file (.h5).", show_default=False),
    validate: bool = typer.Option(False, "--validate",
                                  help="Check the file against schemas/bank.schema.json, its checksums, "
                                  "its digest and its review data; exit 2 naming the first bad element."),
    plot: Optional[Path] = typer.Option(None, "--plot", metavar="DIR",
                                        help="Write PNG figures into DIR (created if missing)."),
    pair: Optional[Tuple[float, float, float, float]] = typer.Option(
        None, "--pair", metavar="ROLL PITCH ROLL PITCH",
        help="Gap between the models nearest two operating points (deg), with its peak frequency."),
    near: Optional[int] = typer.Option(None, "--near", metavar="K",
                                       help="The K cross-cluster pairs closest to the threshold."),
    margins: bool = typer.Option(False, "--margins",
                                 help="Disk-based gain/phase margins (MIMO and loop at a time) and the delay "
                                 "margin per channel of the served unconstrained loop, broken at the torque "
                                 "command, over a grid finer than the build's; worst per controller and "
                                 "overall; with --plot also margins.png."),
    refine: Optional[int] = typer.Option(None, "--refine", metavar="F", min=1, show_default=False,
                                         help=f"With --margins: cut each grid spacing of the build into F "
                                         f"[default: {REFINE}]."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary (and any section asked for) "
                                 "as one JSON object on stdout."),
    trust: Optional[List[Path]] = typer.Option(None, "--trust", "-t", help="Trusted ed25519 public key "
                                               "(OpenSSH or PEM); repeat for several: the bank must be "
                                               "signed by one of them."),
):
    """Review a bank: summary, signature, health, validation, figures, pair and near-threshold queries.

    Without options, prints the summary (its signature line: unsigned; signed and verified
    by a trusted key; or signed, intact, not verified without --trust; a broken signature
    is refused). Each option prints its own section instead; with --json, one object: the
    summary plus "validation", "pair", "near", "margins", "figures". Exit codes: 0 ok; 1 the gap of
    --pair failed to compute; 2 missing, corrupt or foreign bank, a broken signature or
    none by a --trust key, failed --validate, or bad option.
    """
    from bankc import review as rv

    if near is not None and near < 1:
        _fail(f"--near: K must be >= 1, got {near}")
    if refine is not None and not margins:
        _fail("--refine: only with --margins")
    keys = list(trust) if trust else None
    checked = _validated(bank, as_json, keys) if validate else None
    view = checked.view if checked is not None else _opened(bank, keys)
    out = _sections(view, pair, near, plot, (REFINE if refine is None else refine) if margins else None)
    if as_json:
        obj = rv.summary(view)
        if checked is not None:
            obj["validation"] = checked.to_dict()
        obj.update(out)
        typer.echo(rv.to_json(obj))
    elif checked is None and not out:
        _summary_text(rv.summary(view))
    else:
        _sections_text(bank, view, checked, out, plot)


def _opened(bank: Path, trust):
    """The bank for review; exit 2 with one line if it does not load."""
    from bankc import review as rv
    from bankc.errors import BankcValueError, BankError

    try:
        return rv.open_bank(bank, trust)
    except ImportError as exc:
        _fail(str(exc))
    except (BankError, BankcValueError) as exc:
        _fail(str(exc))


def _validated(bank: Path, as_json: bool, trust):
    """The validation of a valid bank; for an invalid one, print the problems and exit 2."""
    from bankc import review as rv
    from bankc.errors import BankcValueError

    try:
        checked = rv.validate(bank, trust=trust)
    except ImportError as exc:
        _fail(str(exc))
    except BankcValueError as exc:  # an unusable --trust key
        _fail(str(exc))
    if not checked.ok:
        first = checked.problems[0]
        if as_json:
            typer.echo(rv.to_json({"validation": checked.to_dict()}))
        where = f" [{first.key}]" if first.key else ""
        typer.echo(f"INVALID {bank}{where}: {first.message}", err=True)
        for extra in checked.problems[1:]:
            typer.echo(f"  also {extra}", err=True)
        raise typer.Exit(2)
    return checked


def _sections(view, pair, near, plot, refine) -> dict:
    """The sections asked for: "pair", "near", "margins" (refine not None), "figures" (file paths as text)."""
    from bankc import review as rv
    from bankc.errors import NumericalError

    out: dict = {}
    if pair is not None:
        try:
            out["pair"] = rv.pair(view, pair[:2], pair[2:])
        except NumericalError as exc:
            _fail(f"--pair: numerical failure: {exc}", 1)
    if near is not None:
        out["near"] = rv.near_threshold(view, near)
    if plot is not None:
        try:
            figs = rv.plot_bank(view, plot)
        except ImportError as exc:
            _fail(f"--plot needs matplotlib (pip install matplotlib): {exc}")
        except OSError as exc:
            _fail(f"--plot: cannot write figures into {plot}: {exc}")
        out["figures"] = {k: str(v) for k, v in figs.files.items()}
    if refine is not None:
        m = rv.margins(view, refine)
        out["margins"] = m.to_dict()
        if plot is not None:
            out["figures"]["margins"] = str(rv.plot_margins(view, m, plot))
    return out


def _sections_text(bank: Path, view, checked, out: dict, plot) -> None:
    if checked is not None:
        typer.echo(f"valid: {bank} (format {view.root['format']} {view.root['format_version']}; "
                   f"layout of {checked.schema}, checksums, content digest and review data checked; "
                   f"{view.signature.describe()})")
        for w in checked.warnings:
            _warn(w)
    if "pair" in out:
        _pair_text(out["pair"])
    if "near" in out:
        _near_text(out["near"], view.threshold)
    if "margins" in out:
        _margins_text(out["margins"])
    if "figures" in out:
        typer.echo(f"figures in {plot}:")
        for name, path in out["figures"].items():
            typer.echo(f"  {name:16s} {path}")


def _at(x: dict) -> str:
    return f"roll {x['roll_deg']:6.1f}, pitch {x['pitch_deg']:6.1f} deg, ctl {x['controller']:2d}"


def _margins_text(m: dict) -> None:
    f, w = m["floors"], m["worst"]
    typer.echo(f"margins of the served unconstrained loop, broken at the torque command: {m['points']} points "
               f"({m['refine']}x the build grid), {m['loops']} loops; balanced disk margins (skew 0), MIMO by "
               f"the {m['mimo_bound']}")
    typer.echo(f"floors      {f['gain_db']:g} dB, {f['phase_deg']:g} deg (MIL-F-9490D), delay "
               f"{f['delay_samples']:g} samples of Ts = {m['sample_time_s'] * 1e3:g} ms")
    mi, la, de = w["mimo"], w["loop_at_a_time"], w["delay"]
    typer.echo(f"worst MIMO  disk {mi['disk']:.4f}  {mi['gain_db']:6.2f} dB  {mi['phase_deg']:5.1f} deg   at {_at(mi)}")
    typer.echo(f"worst loop  disk {la['disk']:.4f}  {la['gain_db']:6.2f} dB  {la['phase_deg']:5.1f} deg   at "
               f"{_at(la)}, channel {'xyz'[la['channel']]}")
    typer.echo(f"worst delay {de['seconds'] * 1e3:.3f} ms = {de['samples']:.3f} samples (crossover "
               f"{de['crossover_rad_s']:.4g} rad/s, phase margin {de['phase_margin_deg']:.1f} deg)   at {_at(de)}, "
               f"channel {'xyz'[de['channel']]}")
    typer.echo("  ctl  points   MIMO disk     dB    deg   loop dB  loop deg   delay ms  samples")
    for c in m["controllers"]:
        if not c["loops"]:
            typer.echo(f"  {c['controller']:3d}       0   (serves no fine point)")
            continue
        mi, la, de = c["mimo"], c["loop_at_a_time"], c["delay"]
        typer.echo(f"  {c['controller']:3d}  {c['loops']:6d}   {mi['disk']:9.4f}  {mi['gain_db']:5.2f}  {mi['phase_deg']:5.1f}"
                   f"   {la['gain_db']:7.2f}  {la['phase_deg']:8.1f}   {de['seconds'] * 1e3:8.3f}  {de['samples']:7.3f}")
    for line in m["warnings"]:
        _warn(line)


def _show(x) -> str:
    return f"{x:.10g}" if isinstance(x, float) else repr(x)


def _diff_text(d: dict) -> None:
    a, b = d["files"]
    typer.echo(f"diff {a} -> {b}")
    if d["identical_content"]:
        typer.echo("content     identical (same content digest); only provenance may differ")
    else:
        da, db = d["content_digest"]
        typer.echo(f"content     differs (digest {da[:12]}... -> {db[:12]}...)")
    cfg = d["config"]
    if not (cfg["changed"] or cfg["only_a"] or cfg["only_b"]):
        typer.echo("config      no key changed")
    for k, (va, vb) in cfg["changed"].items():
        typer.echo(f"config      {k}: {va!r} -> {vb!r}")
    for k, v in cfg["only_a"].items():
        typer.echo(f"config      {k}: {v!r} -> (absent)")
    for k, v in cfg["only_b"].items():
        typer.echo(f"config      {k}: (absent) -> {v!r}")
    for k, (va, vb) in d["summary"].items():
        typer.echo(f"summary     {k}: {_show(va)} -> {_show(vb)}")
    g = d["grid"]
    typer.echo(f"grid        {g['common']} common points ({g['only_a']} only in A, {g['only_b']} only in B)")
    r = d["representatives"]
    typer.echo(f"controllers {r['kept']} representatives kept, {len(r['removed_deg'])} removed, "
               f"{len(r['added_deg'])} added")
    for p in r["removed_deg"]:
        typer.echo(f"              - {_pt(p)}")
    for p in r["added_deg"]:
        typer.echo(f"              + {_pt(p)}")
    s = d["assignment"]
    typer.echo(f"assignment  {s['changed']} common points served by a different representative")
    for p in s["points"]:
        typer.echo(f"              {_pt(p['operating_point_deg'])}: representative at "
                   f"{_pt(p['representative_a_deg'])} -> {_pt(p['representative_b_deg'])}")
    gp = d["gap"]
    typer.echo(f"gap         largest |difference| {gp['max_abs_difference']:.3g}")
    for p in gp["largest"]:
        if p["difference"] == 0.0:
            break
        (pi, pj) = p["operating_points_deg"]
        typer.echo(f"              {_pt(pi)} / {_pt(pj)}: {p['a']:.6f} -> {p['b']:.6f} "
                   f"({p['difference']:+.3g})")


def _check_text(c: dict) -> None:
    tol = c["tolerances"]
    if c["equal"]:
        typer.echo(f"check       equal within tolerance: {c['compared']} elements compared (gap values "
                   f"to {tol['gap']:g}, other floats to {tol['relative']:g} relative; "
                   f"{len(c['not_compared'])} derived figures not compared)")
        return
    typer.secho(f"check       NOT EQUAL: {c['n_differences']} of {c['compared']} elements differ "
                f"beyond tolerance", fg=typer.colors.RED, bold=True)
    for d in c["differences"]:
        typer.echo(f"              {d['path']}: {d['what']}")


@app.command("diff")
def diff_command(
    a: Path = typer.Argument(..., help="The first bank (A).", show_default=False),
    b: Path = typer.Argument(..., help="The second bank (B).", show_default=False),
    top: int = typer.Option(10, "--top", help="How many changed assignments and gap differences to list."),
    check: bool = typer.Option(False, "--check",
                               help="Exit 0 if A and B are the same bank within the tolerances "
                                    "(same config, representatives and assignment; gaps within "
                                    "--gap-tol, other floats within --rtol), 1 if not, listing the "
                                    "largest differences."),
    gap_tol: float = typer.Option(REBUILD_GAP_TOL, "--gap-tol", help="--check: largest absolute difference of a gap value."),
    rtol: float = typer.Option(REBUILD_RTOL, "--rtol",
                               help="--check: largest difference of any other float, relative to max(1, max |value|)."),
    as_json: bool = typer.Option(False, "--json", help="Print the diff as one JSON object on stdout."),
):
    """What changed from bank A to bank B: config keys, M', representatives, assignments, gaps.

    Points are matched by operating point, controllers by their representative's
    operating point. With --check, whether A and B are the same bank but for the round-off
    of a rebuild on another machine or BLAS (their content digests may differ). Exit codes:
    0 compared (with --check: equal within the tolerances); 1 with --check: the banks differ;
    2 a missing, corrupt or foreign bank, or bad option.
    """
    from bankc import review as rv
    from bankc.errors import BankError

    if top < 0:
        _fail(f"--top: must be >= 0, got {top}")
    for name, value in (("--gap-tol", gap_tol), ("--rtol", rtol)):
        if not (value >= 0 and math.isfinite(value)):
            _fail(f"{name}: must be a finite number >= 0, got {value:g}")
    try:
        va, vb = rv.open_bank(a), rv.open_bank(b)
    except BankError as exc:
        _fail(str(exc))
    d = rv.diff(va, vb, top=top)
    if check:
        d["check"] = rv.equal_within(va, vb, gap_tol=gap_tol, rtol=rtol, top=top)
    if as_json:
        typer.echo(rv.to_json(d))
    else:
        _diff_text(d)
        if check:
            _check_text(d["check"])
    if check and not d["check"]["equal"]:
        raise typer.Exit(1)
