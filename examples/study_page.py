"""docs/study.md from ``benchmarks/results/closed_loop_study.json`` (``examples/study.py render``).

Every number on the page is read from that file; the rules and constants are the
docstring of ``examples/study_rules.py``, printed as committed.
"""

from __future__ import annotations

import study_rules as R
from results_page import _f as _fmt
from results_page import _table


def _f(v, spec=".3g") -> str:
    """results_page's cell format ("-" for None and non-finite), three digits by default."""
    return _fmt(v, spec)


def _us(ms) -> str:
    return _f(None if ms is None else 1e3 * ms, ".0f")


def _pair(runs, scen, key, spec=".3g") -> str:
    return f"{_f(runs[scen]['MMPC'].get(key), spec)} / {_f(runs[scen]['LMPC'].get(key), spec)}"


def _run_cells(runs) -> list:
    a, p = runs["attitude"], runs["position"]
    return [_pair(runs, "attitude", "rms_error_norm_deg"), _pair(runs, "attitude", "rms_torque_norm"),
            _pair(runs, "position", "rms_position_error_norm", ".4g"),
            _pair(runs, "position", "rms_position_error_norm_late", ".3g"),
            _pair(runs, "position", "rms_torque_norm"),
            f"{_f(p['MMPC'].get('controller_changes_per_s'), '.3g')} / {_f(a['MMPC'].get('controller_changes_per_s'), '.3g')}",
            f"{a['MMPC'].get('chattering_episodes', 0)} / {p['MMPC'].get('chattering_episodes', 0)}",
            f"{_us(a['MMPC']['compute_ms_median'])} / {_us(p['MMPC']['compute_ms_median'])}",
            f"{_us(a['LMPC']['compute_ms_median'])}"]


_RUN_HEAD = ["s1 error norm [deg] MMPC / LMPC", "s1 torque norm [N m] MMPC / LMPC",
             "helix position RMS [m] MMPC / LMPC", "helix RMS t >= 5 s [m] MMPC / LMPC",
             "helix torque norm [N m] MMPC / LMPC", "controller changes [1/s] helix / s1",
             "chattering episodes s1 / helix", "step median [us] MMPC s1 / helix", "step median [us] LMPC s1"]


def _verdict_cells(verdicts: dict) -> str:
    bad = [k for k, (ok, _) in verdicts.items() if not ok]
    return "**pass**" if not bad else "fail: " + "; ".join(bad)


def rules_section(st: dict) -> list:
    L = ["## Reduction rules", "",
         f"Base: `{st['base']}` (N = 5, yaw weight 1), every rule built from it with its keys changed. "
         "LMPC is the hover model's MPC (a one-point bank at exact hover, the same for every rule). "
         f"Generated {st['generated_utc']} at commit {st['commit']}.", ""]
    rows = []
    for name, r in st["rules"].items():
        b = r["bank"]
        rows.append([f"`{name}`", b["M_reduced"], "yes" if b["hover_is_representative"] else
                     "(" + ", ".join(_f(v, ".3g") for v in b["hover_served_by_deg"]) + ")",
                     f"{_f(b['distance_to_model_deg_median'])} / {_f(b['distance_to_model_deg_max'])}"]
                    + _run_cells(r["runs"]) + [_verdict_cells(st["choice"]["verdicts"][name])])
    L += _table(["rule", "M'", "hover served by [deg]", "point-to-model distance median / max [deg]",
                 *_RUN_HEAD, "acceptance"], rows)
    c = st["choice"]
    L += ["", "Acceptance in detail (measured values):", ""]
    keys = list(next(iter(c["verdicts"].values())))
    L += _table(["rule", *keys], [[f"`{n}`"] + [("pass: " if v[k][0] else "**fail**: ") + v[k][1] for k in keys]
                                  for n, v in c["verdicts"].items()])
    pick = c["rule"]
    if pick is None:
        L += ["", "**No rule meets the acceptance.** The table above gives each rule's failing points.", ""]
    else:
        r = st["rules"][pick]
        L += ["", f"**Chosen: `{pick}`** ({r['bank']['M_reduced']} controllers; the fewest among the rules "
              f"that pass: {', '.join(f'`{n}`' for n in c['passing'])}).", ""]
    return L


def horizon_section(st: dict) -> list:
    L = ["## Horizon and yaw weight", "",
         f"Rule `{st['rule']}`; each (N, yaw weight) also built unreduced (`none`) for the 5 % test. "
         f"Generated {st['generated_utc']} at commit {st['commit']}.", ""]
    rows = []
    for tag, r in st["rows"].items():
        if r["rule"] == "none":
            continue
        u = st["rows"][tag.replace(f"-{r['rule']}", "-none")]["runs"]
        v = st["choice"]["verdicts"][f"N{r['N']}-yw{r['yaw_weight']:g}"]
        p99 = max(r["runs"][s]["MMPC"]["compute_ms_p99"] for s in R.PAPER_SCENARIOS)
        rows.append([r["N"], _f(r["yaw_weight"], "g"), r["bank"]["M_reduced"]] + _run_cells(r["runs"])
                    + [f"{_f(u['attitude']['MMPC']['rms_error_norm_deg'])} / "
                       f"{_f(u['position']['MMPC']['rms_position_error_norm'], '.4g')}", _us(p99),
                       _verdict_cells(v)])
    L += _table(["N", "yaw weight", "M'", *_RUN_HEAD, "unreduced MMPC s1 error / helix RMS",
                 "step p99 [us] MMPC (worst)", "acceptance"], rows)
    c = st["choice"]
    L += ["", "The p99 column is the harness's own timing of these runs, which shared the CPU with the "
          "study's bank builds and other jobs: read it as an upper bound. The interleaved replay of "
          "`benchmarks/bench_closed_loop.py` measures the recommended bank's tail "
          "([docs/results.md](results.md), compute time).", ""]
    L += [f"Step budget {1e6 * R.STEP_BUDGET_S:.0f} us (median, MMPC, worst scenario) at yaw weight 1: "
          + ", ".join(f"N = {n} {'within' if ok else '**over**'}" for n, ok in c["budget"].items()) + ".", ""]
    if c["N"] is None:
        L += ["**No horizon meets the acceptance and the step budget.**", ""]
    else:
        late = c["late_helix_m"]
        L += [f"**Chosen: N = {c['N']}, yaw weight {c['yaw_weight']:g}** (candidates at yaw weight 1: "
              f"{', '.join(str(n) for n in c['candidates'])}; at N = {c['N']} the late helix RMS is "
              f"{_f(late['1'], '.3g')} m with yaw weight 1 and {_f(late[f'{R.YAW_WEIGHT:g}'], '.3g')} m "
              f"with {R.YAW_WEIGHT:g}).", ""]
    return L


def robustness_section(st: dict) -> list:
    L = ["## Robustness", "", f"Bank `{st['bank']}`. Generated {st['generated_utc']} at commit {st['commit']}.", ""]
    rows = []
    for r in st["rows"]:
        n = r["noise"]
        label = "none" if n is None else f"{n['angle_std_deg']:g} deg, {n['rate_std_deg_s']:g} deg/s"
        m, lm = r["runs"]["MMPC"], r["runs"]["LMPC"]
        if r["scenario"] == "attitude":
            score = f"{_f(m['rms_error_norm_deg'])} / {_f(lm['rms_error_norm_deg'])} deg"
        else:
            score = (f"{_f(m['rms_position_error_norm'], '.4g')} / {_f(lm['rms_position_error_norm'], '.4g')} m; "
                     f"late {_f(m['rms_position_error_norm_late'])} / {_f(lm['rms_position_error_norm_late'])} m")
        rows.append([label, "-" if r["seed"] is None else r["seed"], r["scenario"], score,
                     f"{_f(m['rms_torque_norm'])} / {_f(lm['rms_torque_norm'])}",
                     f"{_f(m['tilt_max_deg'], '.0f')} / {_f(lm['tilt_max_deg'], '.0f')}",
                     _f(m.get("controller_changes_per_s")), m.get("chattering_episodes", 0),
                     "yes" if R.diverged(m, r["scenario"]) else "no"])
    L += _table(["noise std (angle, rate)", "seed", "scenario", "score MMPC / LMPC", "torque norm [N m] MMPC / LMPC",
                 "max tilt [deg] MMPC / LMPC", "MMPC changes [1/s]", "MMPC chattering", "MMPC diverged"], rows)
    v = st["verdict"]
    L += ["", f"{v['runs']} runs; diverged: "
          + (", ".join(f"{d['controller']} on {d['scenario']} (noise {d['noise']}, seed {d['seed']})"
                       for d in v["diverged"]) or "none") + ".", ""]
    return L


def independent_section(st: dict) -> list:
    h = st["helix"]
    L = ["## Independent set points", "",
         f"Drawn from seed {st['seed']} (committed in 859fcd6, before any run); run once, on the bank "
         f"`{st['bank']}` of the committed choice ({st['config_commit']}). Generated {st['generated_utc']} "
         f"at commit {st['commit']}.", "",
         "Scenario 1 set points [deg]: " + ", ".join("(" + ", ".join(f"{v:g}" for v in p) + ")"
                                                      for p in st["setpoints_deg"]) + ".",
         f"Helix: radius {h['radius_m']:.3g} m, {h['angular_rate_rad_s']:.3g} rad/s, climb "
         f"{h['climb_rate_m_s']:.3g} m/s, yaw " + " / ".join(f"{v:g}" for v in h["yaw_sequence_deg"]) + " deg.", ""]
    for scen, runs in st["runs"].items():
        rows = [[n, _f(m["rms_error_norm_deg"]), ", ".join(_f(v) for v in m["rms_error_deg"]),
                 _f(m["rms_torque_norm"]), _f(m.get("rms_position_error_norm"), ".4g"),
                 _f(m.get("rms_position_error_norm_late")), _f(m.get("settling_time_max")),
                 _us(m["compute_ms_median"]), _f(m.get("controller_changes_per_s")),
                 m.get("chattering_episodes", "-")] for n, m in runs.items()]
        L += [f"### {scen}", ""] + _table(
            ["controller", "error norm [deg]", "roll, pitch, yaw RMS [deg]", "torque norm [N m]",
             "position RMS [m]", "position RMS t >= 5 s [m]", "settle max [s]", "step median [us]",
             "changes [1/s]", "chattering"], rows) + [""]
    a, p = st["runs"]["attitude-independent"], st["runs"]["position-independent"]
    e, el = a["MMPC"]["rms_error_norm_deg"], a["LMPC"]["rms_error_norm_deg"]
    pm, pl = p["MMPC"]["rms_position_error_norm"], p["LMPC"]["rms_position_error_norm"]
    L += [f"Acceptance on these set points: scenario-1 MMPC error norm {_f(e)} vs LMPC {_f(el)} deg: "
          + ("**pass**" if e <= el else "**fail**") + f"; helix position RMS MMPC / LMPC {pm / pl:.3f} "
          f"(<= {R.HELIX_RATIO:g}): " + ("**pass**" if pm <= R.HELIX_RATIO * pl else "**fail**") + ".", ""]
    return L


def render(data: dict) -> str:
    L = ["# The study behind the recommended bank", "",
         "Generated by `python examples/study.py STAGE` (stages `rules`, `horizon`, `robustness`, "
         "`independent`; `render` re-renders). Every measured number on this page comes from "
         "`benchmarks/results/closed_loop_study.json`; do not edit by hand.", "",
         "## Rules and constants (fixed before any run)", "", R.__doc__.strip(), ""]
    if "rules" in data:
        u = data["rules"]["rules"]["none"]["bank"]
        L += [f"Measured with the unreduced base bank: slowest own closed loop "
              f"{u['slowest_time_constant_s']:.3g} s (the slowdown argument's input).", ""]
        L += rules_section(data["rules"])
    for key, section in (("horizon", horizon_section), ("robustness", robustness_section),
                         ("independent", independent_section)):
        if key in data:
            L += section(data[key])
    return "\n".join(L)
