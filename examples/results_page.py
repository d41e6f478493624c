"""docs/results.md from the numbers ``examples/results.py`` measured (no simulation here).

Every number on the page is read from the data dict; the paper's Table I (:data:`PAPER`)
is the one set of numbers typed in, from the paper.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

NAMES = ["MMPC", "LMPC", "NMPC", "INDI", "SMC"]
#: The paper's Table I (section IV-A), as printed; the paper gives no units.
PAPER = {
    "MMPC": {"err": (0.0313, 0.0263, 0.1494), "tau": (0.1517, 0.1587, 0.0329)},
    "LMPC": {"err": (0.0517, 0.0451, 0.1948), "tau": (0.0962, 0.2165, 0.1748)},
    "NMPC": {"err": (0.0242, 0.0447, 0.0902), "tau": (0.2396, 0.2531, 0.0546)},
    "INDI": {"err": (3.4158, 3.4690, 8.8996), "tau": (0.0262, 0.0264, 0.0521)},
    "SMC": {"err": (5.1953, 4.9202, 11.3058), "tau": (0.1620, 0.1743, 0.0847)},
}
LABELS = [("phi", "rms_error_deg", 0), ("theta", "rms_error_deg", 1), ("psi", "rms_error_deg", 2),
          ("tau_x", "rms_torque", 0), ("tau_y", "rms_torque", 1), ("tau_z", "rms_torque", 2)]


def _f(v, spec=".4g") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v + 0 if isinstance(v, int) else float(v) + 0.0, spec)  # no "-0.00"


def _norm(v) -> float:
    return float(np.linalg.norm(np.asarray(v, dtype=float)))


def _table(header, rows) -> list:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return out + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]


def _settle(m) -> float:
    s = m.get("settling_time_max")
    return math.inf if s is None else float(s)


def _overshoot(m, axis=None) -> float:
    vals = []
    for seg in m["segments"]:
        o = [np.nan if v is None else v for v in seg["overshoot_deg"]]
        o = o if axis is None else [o[axis]]
        vals += [v for v in o if np.isfinite(v)]
    return float(max(vals)) if vals else float("nan")


def _than(ratio: float, below: str, above: str) -> str:
    """Words for a ratio to 1, 'the same to three digits' when it rounds to 1.000."""
    return "the same to three digits" if abs(ratio - 1.0) < 5e-4 else (below if ratio < 1 else above)


def _order(values: dict) -> str:
    return " < ".join(sorted(values, key=lambda k: values[k] if math.isfinite(values[k]) else math.inf))


def _bin_label(t) -> str:
    lo, hi = t
    return f"{lo:g}-{hi:g}" if hi is not None else f">= {lo:g}"


def _diag(v) -> str:
    return v if isinstance(v, str) else "diag(" + ", ".join(f"{x:g}" for x in v) + ")"


def paper_metrics() -> dict:
    return {n: {"rms_error_deg": v["err"], "rms_torque": v["tau"]} for n, v in PAPER.items()}


# ---- the paper's statements ---------------------------------------------------------------

def claims(metrics: dict, helix: dict | None, bench: dict | None = None) -> list:
    """The paper's statements of section IV, each as (statement, holds, evidence)."""
    err = {n: _norm(m["rms_error_deg"]) for n, m in metrics.items()}
    tau = {n: _norm(m["rms_torque"]) for n, m in metrics.items()}
    out = []

    def add(text, ok, evidence):
        out.append((text, bool(ok), evidence))

    if set(NAMES) <= set(metrics):
        ranked = sorted(err, key=err.get)
        add("NMPC is the most accurate, followed closely by MMPC", ranked[:2] == ["NMPC", "MMPC"],
            "error: " + _order(err))
        add("even LMPC has smaller errors than INDI and SMC", err["LMPC"] < min(err["INDI"], err["SMC"]),
            f"LMPC {err['LMPC']:.3g}, INDI {err['INDI']:.3g}, SMC {err['SMC']:.3g} deg")
        add("INDI uses the least control effort", min(tau, key=tau.get) == "INDI", "torque: " + _order(tau))
    if set(NAMES) <= set(metrics) and all("segments" in m for m in metrics.values()):
        st = {n: _settle(m) for n, m in metrics.items()}
        add("SMC is the slowest (largest settling time)", max(st, key=lambda k: st[k]) == "SMC",
            "settling max: " + ", ".join(f"{n} {_f(st[n], '.3g')}" for n in NAMES) + " s")
        add("NMPC is the quickest", min(st, key=lambda k: st[k]) == "NMPC", "settling max: " + _order(st))
        po = {n: _overshoot(m, axis=1) for n, m in metrics.items()}
        add("NMPC has large overshoots in pitch (the largest)",
            max(po, key=lambda k: np.nan_to_num(po[k])) == "NMPC",
            "pitch overshoot: " + ", ".join(f"{n} {_f(po[n], '.3g')}" for n in NAMES) + " deg")
        mpcs = [n for n in ("MMPC", "LMPC", "NMPC") if n in metrics]
        add("INDI exhibits overshoots (more than the MPCs)",
            _overshoot(metrics["INDI"]) > max(_overshoot(metrics[n]) for n in mpcs),
            "largest overshoot: " + ", ".join(f"{n} {_f(_overshoot(metrics[n]), '.3g')}" for n in NAMES) + " deg")
    if "MMPC" in metrics and "LMPC" in metrics:
        add("MMPC needs less effort than LMPC", tau["MMPC"] < tau["LMPC"],
            f"MMPC {tau['MMPC']:.4g}, LMPC {tau['LMPC']:.4g} N m")
        if "NMPC" in metrics:
            add("MMPC needs less effort than NMPC", tau["MMPC"] < tau["NMPC"],
                f"MMPC {tau['MMPC']:.4g}, NMPC {tau['NMPC']:.4g} N m")
        add("MMPC has a smaller error than LMPC", err["MMPC"] < err["LMPC"],
            f"MMPC {err['MMPC']:.4g}, LMPC {err['LMPC']:.4g} deg (ratio {err['MMPC'] / err['LMPC']:.3f})")
    if helix is not None:
        pe = {n: m["rms_position_error_norm"] for n, m in helix.items()}
        pl = {n: m["rms_position_error_norm_late"] for n, m in helix.items()}
        he = {n: _norm(m["rms_error_deg"]) for n, m in helix.items()}
        ht = {n: _norm(m["rms_torque"]) for n, m in helix.items()}
        add("helix: MMPC tracks the position more accurately than LMPC", pe["MMPC"] < pe["LMPC"],
            f"MMPC {pe['MMPC']:.4g}, LMPC {pe['LMPC']:.4g} m")
        add("helix, after the start (t >= 5 s): MMPC tracks the position more accurately than LMPC",
            pl["MMPC"] < pl["LMPC"], f"MMPC {pl['MMPC']:.3g}, LMPC {pl['LMPC']:.3g} m")
        add("helix: MMPC tracks the attitude reference more accurately than LMPC", he["MMPC"] < he["LMPC"],
            f"MMPC {he['MMPC']:.4g}, LMPC {he['LMPC']:.4g} deg")
        add("helix: MMPC's torques are smaller than LMPC's", ht["MMPC"] < ht["LMPC"],
            f"MMPC {ht['MMPC']:.4g}, LMPC {ht['LMPC']:.4g} N m")
    if bench is not None:
        add("MMPC's running time is comparable to LMPC's (median within 1.5x)", bench["ratio_mmpc_lmpc"] <= 1.5,
            f"MMPC / LMPC {bench['ratio_mmpc_lmpc']:.2f}")
        if "ratio_nmpc_mmpc" in bench:
            add("MMPC is much cheaper than NMPC (>= 100x)", bench["ratio_nmpc_mmpc"] >= 100,
                f"NMPC / MMPC {bench['ratio_nmpc_mmpc']:.0f}x")
    return out


# ---- sections -------------------------------------------------------------------------------

def setup_section(banks: dict) -> list:
    L = ["## Setup", "",
         "* **Plant**: the nonlinear quaternion rigid body of eq. 1-5, RK4 at 1 kHz, ideal rotors, no "
         "sensor noise, the vehicle of each bank's stored build config. The rotors are driven by the "
         "exact mixer of `bankc.quadrotor` (`Rotors.allocate`): every torque inside the rotor polytope "
         "at the commanded thrust is realised exactly with that thrust; a demand outside it keeps "
         "thrust first, then roll/pitch, then yaw.",
         "* **Controllers** at 250 Hz, each told the commanded thrust: MMPC = the flight runtime on the "
         "bank (its QP's rotor rows moved to the thrust); LMPC = the same runtime on a one-point bank "
         "built from the same config at exact hover (the paper's LMPC); NMPC = CasADi + IPOPT on eq. 5 "
         "with the bank's N, Ts, the LMPC controller's Q, R, P and the same rotor polytope at the "
         "commanded thrust; INDI and SMC with the evaluation package's default gains, saturated into "
         "the same polytope. Nobody was retuned for this page.",
         "* **Scenarios**: 1 = seven attitude set points held 3 s each, up to (-20, 40, 60) deg; 1-wide = "
         "six set points up to 75 deg (outside the +-60 deg envelope); 2 = the helix [5 sin 0.5t, "
         "5 cos 0.5t, t] m for 20 s with yaw 0 / 50 / -50 / 0 deg, through the same position SMC for "
         "both attitude controllers. The helix starts 5 m from its reference, so its whole-run RMS is "
         "mostly that start; the RMS over t >= 5 s shows the tracking.", ""]
    rows = []
    for stem, e in banks.items():
        i = e["info"]
        rule = (f"{i['method']}" + (", hover pinned" if i["pinned_deg"] else "")
                + (f", cap {i['max_distance_deg']:g} deg" if i["max_distance_deg"] else "")
                + (f", slowdown {i['max_slowdown']:g}" if i["max_slowdown"] else "")
                + (f", hysteresis {i['hysteresis_deg']:g} deg" if i["hysteresis_deg"] else ""))
        rows.append([f"`{stem}`", i["path"], f"{i['grid'][0]} x {i['grid'][1]}" if i["grid"] else "list",
                     f"{i['M']} -> {i['M_reduced']}", rule, i["horizon"], f"{i['k_torque']:.4g}",
                     _diag(i["Q"]), _diag(i["P"]), _diag(i["R"]), f"{i['yaw_weight']:g}",
                     ", ".join(f"{u:.3g}" for u in i["u_max"]) + f" ({i['input_limits']} rows)",
                     f"{i['mode']}, {i['lam']:g}", f"`{i['digest'][:12]}`"])
    L += _table(["bank", "file", "grid", "M -> M'", "reduction", "N", "kQ", "Q", "P", "R", "yaw weight",
                 "torque box [N m]", "switching", "digest"], rows)
    L += ["", "`paper` is the paper read literally (its printed kQ and weights); `tuned` a realistic kQ "
          "and fast weights with the paper's reduction rule; `flight` the recommended bank (its config "
          "`examples/flight.toml` says why each value differs from the paper; the study behind it is "
          "[docs/study.md](study.md)).", ""]
    return L


def table_one_section(banks: dict) -> list:
    L = ["## Table I: RMS attitude errors and torques, scenario 1", "",
         "Measured: RMS over the whole run of the wrapped error x - x_ref in **deg**, of the commanded "
         "torques in **N m**. The paper prints no units, and its columns do not share a scale we can "
         "infer (MPC errors of 0.03 against INDI's 3.4), so the paper's values are shown as printed and "
         "compared by **ratios to MMPC in the same row** and by the **orderings** they imply, never by "
         "value.", ""]
    pm = paper_metrics()
    for stem, e in banks.items():
        m = e["runs"]["attitude"]["metrics"]
        rows = [[lab] + [_f(m[n][key][ax]) for n in NAMES] + [_f(pm[n][key][ax]) for n in NAMES]
                for lab, key, ax in LABELS]
        rows.append(["**norm**"] + [_f(_norm(m[n]["rms_error_deg"])) for n in NAMES]
                    + [_f(_norm(pm[n]["rms_error_deg"])) for n in NAMES])
        rows.append(["**torque norm**"] + [_f(_norm(m[n]["rms_torque"])) for n in NAMES]
                    + [_f(_norm(pm[n]["rms_torque"])) for n in NAMES])
        L += [f"### bank `{stem}`", ""]
        L += _table(["", *(f"{n} measured" for n in NAMES), *(f"{n} paper" for n in NAMES)], rows)
        L += ["", "Ratio to MMPC in the same row (measured / paper):", ""]
        rows = [[lab] + [f"{_f(m[n][key][ax] / m['MMPC'][key][ax], '.3g')} / "
                         f"{_f(pm[n][key][ax] / pm['MMPC'][key][ax], '.3g')}" for n in NAMES[1:]]
                for lab, key, ax in LABELS]
        L += _table(["", *NAMES[1:]], rows) + [""]
    return L


def claims_section(banks: dict) -> list:
    L = ["## The paper's statements, checked", "",
         "Each statement of section IV, evaluated on the measured runs and, where Table I can decide it, "
         "on the paper's own numbers. *error* and *torque* are the Euclidean norms of the three RMS "
         "values; compute times are the benchmark's medians of the same run.", ""]
    stems = list(banks)
    paper_claims = {c[0]: c for c in claims(paper_metrics(), None)}
    per_bank = {s: {c[0]: c for c in claims(banks[s]["runs"]["attitude"]["metrics"],
                                             banks[s]["runs"]["helix"]["metrics"], banks[s].get("bench"))}
                for s in stems}
    rows = []
    for text in per_bank[stems[0]]:
        pc = paper_claims.get(text)
        row = [text, "-" if pc is None else ("yes" if pc[1] else "no")]
        for s in stems:
            c = per_bank[s][text]
            row.append(f"{'**holds**' if c[1] else '**does not hold**'}: {c[2]}")
        rows.append(row)
    return L + _table(["statement", "paper's Table I", *(f"bank `{s}`" for s in stems)], rows) + [""]


def setpoint_section(banks: dict) -> list:
    L = ["## Scenario 1 per set point: settling, overshoot, residual", "",
         "Settling: time after the set point change from which every axis stays within 2 deg until the "
         "next change ('-': never). Overshoot: largest excursion beyond the set point in the direction of "
         "the step, over the axes that step by more than 2 deg. Residual: largest |error| over the axes "
         "at the last sample of the set point.", ""]
    for stem, e in banks.items():
        m = e["runs"]["attitude"]["metrics"]
        rows = []
        for i, seg in enumerate(m["MMPC"]["segments"]):
            sp = "(" + ", ".join(f"{a:g}" for a in np.round(seg["setpoint_deg"], 1)) + ")"
            cells = []
            for n in NAMES:
                s = m[n]["segments"][i]
                over = [v for v in s["overshoot_deg"] if v is not None]
                cells.append(f"{_f(s['settling_time'], '.3f')} / {_f(max(over) if over else None, '.2f')}"
                             f" / {_f(max(abs(v) for v in s['residual_deg']), '.2f')}")
            rows.append([sp] + cells)
        L += [f"### bank `{stem}`", ""]
        L += _table(["set point [deg]", *(f"{n} settle s / over deg / resid deg" for n in NAMES)], rows) + [""]
    return L


def compute_section(banks: dict) -> list:
    L = ["## Compute time per step", "",
         "From `benchmarks/bench_closed_loop.py`: each controller flies scenario 1, then its own run is "
         "replayed (same states, references and thrusts, so the same QPs / NLPs and warm starts; the "
         "replayed torques equal the logged ones to the digit shown) with the controllers interleaved in "
         "blocks of 250 steps, so machine load hits all alike. Shared 2-core machine: read the ratios. "
         "The harness column is the median the closed-loop run itself measured.", ""]
    rows = []
    for stem, e in banks.items():
        b = e["bench"]
        for n, t in b["timing"].items():
            rows.append([f"`{stem}`", n, _f(t["median_us"], ".1f"), _f(t["p99_us"], ".1f"),
                         _f(b["harness_median_us"][n], ".1f"), _f(t["replay_max_torque_diff"], ".1e")])
    L += _table(["bank", "controller", "median us", "p99 us", "harness median us", "replay max |du| N m"], rows)
    L += [""] + [f"* `{s}`: MMPC / LMPC median **{e['bench']['ratio_mmpc_lmpc']:.2f}**; MMPC / LMPC-grid "
                 f"{e['bench']['ratio_mmpc_lmpc_grid']:.2f}; NMPC / MMPC "
                 f"**{e['bench'].get('ratio_nmpc_mmpc', float('nan')):.0f}x**." for s, e in banks.items()]
    L += ["", "`LMPC-grid` is the runtime's `LMPC(bank)` on the bank itself (the representative nearest "
          "hover, selected by the O(1) grid selector; on a bank with hover pinned, the hover controller "
          "itself). The one-point hover bank is a *list* envelope, whose selector costs a few us more: the "
          "gap between LMPC and LMPC-grid is selection overhead, not the QP.", ""]
    return L


def prediction_section(banks: dict, figure: str) -> list:
    L = ["## Open-loop prediction error over the horizon", "",
         "Along MMPC's scenario-1 run, from every sample: MMPC's selected model and the hover model "
         "(LMPC's) predict N steps from the true state under the torques the rotors realised; the "
         "nonlinear plant is run from the same state with the same torques. Norm of the (roll, pitch, "
         "yaw) error after N steps, RMS per bin of the tilt at the start.", ""]
    for stem, e in banks.items():
        p = e["bench"]["prediction"]
        rows = [[_bin_label(r["tilt_deg"]), r["starts"], _f(r["selected_rms_deg"]), _f(r["hover_rms_deg"]),
                 _f(r["ratio"], ".3f")] for r in p["bins"]]
        o = p["overall"]
        rows.append(["all", o["starts"], _f(o["selected_rms_deg"]), _f(o["hover_rms_deg"]),
                     _f(o["selected_rms_deg"] / o["hover_rms_deg"], ".3f")])
        L += [f"### bank `{stem}` (N = {p['horizon']})", ""]
        L += _table(["tilt [deg]", "starts", "selected [deg]", "hover [deg]", "selected / hover"], rows) + [""]
    L += [f"![prediction error by tilt]({figure})", ""]
    return L


def switching_section(banks: dict) -> list:
    L = ["## Soft switching: mode x lambda on scenario 1", "",
         "MMPC alone, from `benchmarks/bench_closed_loop.py`. Torque jump: largest |u_k - u_{k-1}|_inf at "
         "the first step of a switch, within its N steps, and elsewhere (set-point changes excluded). "
         "*err*: norm of the RMS errors.", ""]
    rows = []
    for stem, e in banks.items():
        for s in e["bench"]["switching"].values():
            rows.append([f"`{stem}`", s["mode"], _f(s["lam"], "g"), s["switches"], _f(s["jump_at_switch"]),
                         _f(s["jump_during_switch"]), _f(s["jump_elsewhere"]), _f(s["rms_error_norm_deg"]),
                         _f(s["settling_time_max"], ".3f")])
    return L + _table(["bank", "mode", "lambda", "switches", "jump at switch N m", "jump in switch N m",
                       "jump elsewhere N m", "err deg", "settle max s"], rows) + [""]


def wide_section(banks: dict) -> list:
    L = ["## Scenario 1 wide (set points to 75 deg, beyond the envelope)", ""]
    for stem, e in banks.items():
        m = e["runs"]["attitude-wide"]["metrics"]
        rows = [[lab] + [_f(m[n][key][ax]) for n in NAMES] for lab, key, ax in LABELS]
        rows.append(["error norm [deg]"] + [_f(m[n]["rms_error_norm_deg"]) for n in NAMES])
        rows.append(["settle max [s]"] + [_f(m[n]["settling_time_max"], ".3f") for n in NAMES])
        L += [f"### bank `{stem}`", ""] + _table(["", *NAMES], rows) + [""]
    return L


def helix_section(banks: dict) -> list:
    L = ["## Scenario 2: helix, MMPC vs LMPC", "",
         "Controller changes and chattering (a pair of controllers alternating within 0.1 s for more "
         "than 3 switches, counted in episodes) are MMPC's; thrust excess: how far the realised thrust "
         "rose above the position controller's command (the old mixer's defect), largest over the run.", ""]
    rows = []
    for stem, e in banks.items():
        m, x = e["runs"]["helix"]["metrics"], e["runs"]["helix"]["extras"]
        for n in m:
            rows.append([f"`{stem}`", n, _f(m[n]["rms_position_error_norm"]),
                         _f(m[n]["rms_position_error_norm_late"], ".3g"),
                         ", ".join(_f(v) for v in m[n]["rms_position_error"]),
                         ", ".join(_f(v) for v in m[n]["rms_error_deg"]),
                         ", ".join(_f(v) for v in m[n]["rms_torque"]), _f(m[n]["rms_torque_norm"]),
                         _f(m[n].get("controller_changes_per_s"), ".3g"), _f(m[n].get("chattering_episodes")),
                         _f(x[n]["tilt_max_deg"], ".0f"), _f(x[n]["thrust_excess_max_N"], ".2g")])
    return L + _table(["bank", "controller", "position RMS [m]", "t >= 5 s [m]", "x, y, z [m]",
                       "roll, pitch, yaw RMS [deg]", "tau RMS [N m]", "torque norm [N m]", "changes [1/s]",
                       "chattering", "max tilt [deg]", "thrust excess [N]"], rows) + [""]


def figures_section(banks: dict) -> list:
    L = ["## Figures", ""]
    for stem, e in banks.items():
        for scen in ("attitude", "attitude-wide", "helix"):
            for f in e["runs"][scen]["figures"]:
                L.append(f"![{stem} {scen} {Path(f).stem.split('-')[-1]}]({f})")
        L.append("")
    return L


def findings_section(banks: dict) -> list:
    """What the numbers say, per bank, in words; every number read from the data."""
    L = ["## What holds and what does not", ""]
    for stem, e in banks.items():
        m, h, b = e["runs"]["attitude"]["metrics"], e["runs"]["helix"]["metrics"], e["bench"]
        err = {n: _norm(m[n]["rms_error_deg"]) for n in NAMES}
        tau = {n: _norm(m[n]["rms_torque"]) for n in NAMES}
        held = claims(m, h, b)
        ok = [c[0] for c in held if c[1]]
        r_e, r_t = err["MMPC"] / err["LMPC"], tau["MMPC"] / tau["LMPC"]
        pe = {n: h[n]["rms_position_error_norm"] for n in h}
        pl = {n: h[n]["rms_position_error_norm_late"] for n in h}
        chat = h["MMPC"].get("chattering_episodes", 0)
        ep = e["runs"]["helix"]["extras"]["MMPC"].get("chattering", [])
        L.append(
            f"* **bank `{stem}`** (M' = {e['info']['M_reduced']}): scenario-1 error order {_order(err)}, torque "
            f"order {_order(tau)}. MMPC / LMPC: error {r_e:.3f} ({_than(r_e, 'better', 'worse')}), torque "
            f"{r_t:.3f} ({_than(r_t, 'less effort', 'more effort')}); MMPC / NMPC error "
            f"{err['MMPC'] / err['NMPC']:.3f}. Helix position RMS MMPC {pe['MMPC']:.3g} m, LMPC "
            f"{pe['LMPC']:.3g} m (ratio {pe['MMPC'] / pe['LMPC']:.3f}); after t >= 5 s {pl['MMPC']:.3g} vs "
            f"{pl['LMPC']:.3g} m (ratio {pl['MMPC'] / pl['LMPC']:.3f}); MMPC changes controller "
            f"{_f(h['MMPC'].get('controller_changes_per_s'), '.3g')} times per second in the helix, "
            f"{chat} chattering episode{'s' if chat != 1 else ''}"
            + (f" (the first between controllers {ep[0]['pair'][0]} and {ep[0]['pair'][1]} from t = "
               f"{ep[0]['t_start']:.2f} s, {ep[0]['switches']} switches)" if chat else "")
            + f". Compute: MMPC / LMPC "
            f"{b['ratio_mmpc_lmpc']:.2f}, NMPC / MMPC {b.get('ratio_nmpc_mmpc', float('nan')):.0f}x. "
            f"{len(ok)} of the {len(held)} statements above hold.")
    L.append("")
    for stem, e in banks.items():
        i, m = e["info"], e["runs"]["attitude"]["metrics"]
        if i["u_max"][2] >= i["u_max"][0]:
            continue
        segs = m["MMPC"]["segments"]
        yaw_i = next((k for k, sg in enumerate(segs) if abs(sg["step_deg"][2]) > 2
                      and max(abs(v) for v in sg["setpoint_deg"][:2]) < 1e-9), None)
        if yaw_i is None:
            continue
        step = abs(segs[yaw_i]["step_deg"][2])
        acc = e["info"]["yaw_torque_hover"] / i["inertia_diag"][2]
        over = {n: m[n]["segments"][yaw_i]["overshoot_deg"][2] for n in NAMES}
        settle = {n: m[n]["segments"][yaw_i]["settling_time"] for n in NAMES}
        L.append(
            f"**Yaw authority (bank `{stem}`).** At hover thrust the rotors give at most "
            f"{e['info']['yaw_torque_hover']:.3g} N m of yaw torque ({acc:.2f} rad/s^2 on J_z = "
            f"{i['inertia_diag'][2]:g} kg m^2): the {step:.0f} deg yaw step needs at least "
            f"{2.0 * math.sqrt(math.radians(step) / acc):.2f} s even bang-bang, against an MPC horizon of "
            f"N Ts = {1e3 * i['horizon'] * i['sample_time_s']:g} ms. Yaw overshoot on that step: "
            + ", ".join(f"{n} {_f(over[n], '.1f')}" for n in NAMES) + " deg; settling: "
            + ", ".join(f"{n} {_f(settle[n], '.2f')}" for n in NAMES) + " s.")
        L.append("")
    return L


def render(data: dict) -> str:
    banks = data["banks"]
    L = ["# Closed-loop results", "",
         f"Generated by `python examples/results.py` ({data['generated_utc']}, commit {data['commit']}"
         f"{', QUICK: 6 s scenarios' if data['quick'] else ''}). Every measured number on this page comes "
         "from that script (raw numbers: `benchmarks/results/closed_loop.json`); do not edit by hand. One "
         "scenario at a time: `examples/scenario1.sh BANK` (Table I, Fig. 3), `examples/scenario1.sh BANK "
         "docs/figures attitude-wide`, `examples/helix.sh BANK` (Figs. 4-8), "
         "`python benchmarks/bench_closed_loop.py --bank BANK`. The study that chose the recommended bank "
         "(reduction rules, horizon, yaw weight, robustness, independent set points) is "
         "[docs/study.md](study.md).", ""]
    L += setup_section(banks) + table_one_section(banks) + claims_section(banks) + findings_section(banks)
    L += setpoint_section(banks) + helix_section(banks) + compute_section(banks)
    L += prediction_section(banks, data["figures"]["prediction"]) + switching_section(banks)
    L += wide_section(banks) + figures_section(banks)
    return "\n".join(L)


def readme_snippet(data: dict, study: dict | None = None) -> str:
    """The README's "Closed-loop results" section: every number from ``data`` (this page's
    runs) and ``study`` (``benchmarks/results/closed_loop_study.json``)."""
    banks = data["banks"]
    L = ["## Closed-loop results", "",
         "Measured on the committed banks by `python examples/results.py` (all tables and figures: "
         "[docs/results.md](docs/results.md)) and by the study that chose the recommended bank, "
         "`python examples/study.py rules|horizon|robustness|independent` "
         "([docs/study.md](docs/study.md)). One run at a time: `bankc simulate --scenario attitude|helix "
         "--bank banks/flight.h5`, `python benchmarks/bench_closed_loop.py --bank banks/flight.h5`.", "",
         "| bank | M' | scenario-1 error norm [deg] MMPC / LMPC / NMPC / INDI / SMC | torque norm [N m] "
         "MMPC / LMPC / NMPC | helix position RMS [m] MMPC / LMPC (t >= 5 s) | chattering | step median [us] "
         "MMPC / LMPC / NMPC |", "|---|---|---|---|---|---|---|"]
    for stem, e in banks.items():
        m, h, t = e["runs"]["attitude"]["metrics"], e["runs"]["helix"]["metrics"], e["bench"]["timing"]
        L.append(f"| `{stem}` | {e['info']['M_reduced']} | "
                 + " / ".join(f"{_norm(m[n]['rms_error_deg']):.3g}" for n in NAMES) + " | "
                 + " / ".join(f"{_norm(m[n]['rms_torque']):.3g}" for n in NAMES[:3]) + " | "
                 f"{h['MMPC']['rms_position_error_norm']:.3g} / {h['LMPC']['rms_position_error_norm']:.3g} "
                 f"({h['MMPC']['rms_position_error_norm_late']:.2g} / {h['LMPC']['rms_position_error_norm_late']:.2g})"
                 f" | {h['MMPC'].get('chattering_episodes', 0)} | {t['MMPC']['median_us']:.1f} / "
                 f"{t['LMPC']['median_us']:.1f} / {t.get('NMPC', {}).get('median_us', float('nan')):.0f} |")
    if "flight" in banks:
        L += _readme_findings(banks["flight"], study)
    return "\n".join(L)


def _readme_findings(f: dict, study: dict | None) -> list:
    """The README's bullets on the recommended bank (numbers from its runs and the study)."""
    L = []
    m, h, b = f["runs"]["attitude"]["metrics"], f["runs"]["helix"]["metrics"], f["bench"]
    err = {n: _norm(m[n]["rms_error_deg"]) for n in NAMES}
    tau = {n: _norm(m[n]["rms_torque"]) for n in NAMES}
    held = claims(m, h, b)
    L += ["", f"The recommended bank is **`banks/flight.h5`** ([`examples/flight.toml`](examples/flight.toml), "
          f"{f['info']['M']} -> {f['info']['M_reduced']} controllers): the paper's nu-gap cover on an "
          f"{f['info']['grid'][0]} x {f['info']['grid'][1]} grid with hover pinned, "
          f"{f['info']['hysteresis_deg']:g} deg selection hysteresis, N = {f['info']['horizon']}, yaw weight "
          f"{f['info']['yaw_weight']:g}, each chosen by a rule committed before the runs."]
    if study and "rules" in study:
        c = study["rules"]["choice"]
        L += ["", f"* **Reduction rule**: {len(c['passing'])} of {len(c['verdicts']) - 1} rules met the study's "
              f"acceptance; `{c['rule']}` has the fewest controllers. The paper's rule as is fails it: "
              + "; ".join(txt for k, (ok, txt) in c["verdicts"]["paper"].items() if not ok)
              + " against the unreduced grid."]
    if study and "horizon" in study:
        hc = study["horizon"]["choice"]
        late = hc["late_helix_m"]
        horizons = sorted({r["N"] for r in study["horizon"]["rows"].values()})
        L.append(f"* **Horizon**: N = {hc['N']} (the shortest within 5 % of the best scenario-1 error among "
                 f"{', '.join(str(n) for n in horizons)}); **yaw weight** {hc['yaw_weight']:g}: MMPC's helix "
                 f"RMS after 5 s {late['1']:.3g} -> {late[format(hc['yaw_weight'], 'g')]:.3g} m.")
    L.append("* **The paper's statements that hold on `flight`**: "
             + "; ".join(f"{c[0]} ({c[2]})" for c in held if c[1]) + ".")
    L.append("* **Those that do not**: " + "; ".join(f"{c[0]} ({c[2]})" for c in held if not c[1]) + ".")
    L.append(f"* In scenario 1 MMPC is {100 * (1 - err['MMPC'] / err['LMPC']):.1f} % more accurate than LMPC "
             f"and uses {100 * (tau['MMPC'] / tau['LMPC'] - 1):.1f} % more torque (NMPC: "
             f"{100 * (1 - err['NMPC'] / err['MMPC']):.1f} % more accurate than MMPC, "
             f"{100 * (1 - tau['NMPC'] / tau['MMPC']):.1f} % less torque). In the helix MMPC changes controller "
             f"{_f(h['MMPC'].get('controller_changes_per_s'), '.2g')} times per second and the two track alike "
             f"(position RMS ratio {h['MMPC']['rms_position_error_norm'] / h['LMPC']['rms_position_error_norm']:.3f}, "
             f"after 5 s {h['MMPC']['rms_position_error_norm_late'] / h['LMPC']['rms_position_error_norm_late']:.3f}).")
    if study and "robustness" in study:
        v = study["robustness"]["verdict"]
        per = {}
        for r in study["robustness"]["rows"]:
            n = r["noise"]
            key = "no noise" if n is None else f"{n['angle_std_deg']:g} deg / {n['rate_std_deg_s']:g} deg/s"
            per[key] = per.get(key, 0) + r["runs"]["MMPC"].get("chattering_episodes", 0)
        L.append(f"* **Robustness**: {v['runs']} runs (MMPC and LMPC; scenario 1, the helix and the helix with "
                 f"mirrored yaw steps; sensor noise at two levels, 3 seeds each), {len(v['diverged'])} diverged. "
                 "MMPC's chattering episodes, summed over the runs: "
                 + ", ".join(f"{k} {c}" for k, c in per.items()) + ".")
    if study and "independent" in study:
        a = study["independent"]["runs"]["attitude-independent"]
        p = study["independent"]["runs"]["position-independent"]
        L.append("* **Independent set points** (seed committed before any run): scenario-1 error norm "
                 + ", ".join(f"{n} {a[n]['rms_error_norm_deg']:.3g}" for n in a) + " deg; helix position RMS "
                 + ", ".join(f"{n} {p[n]['rms_position_error_norm']:.4g}" for n in p) + " m.")
    return L
