"""Flight runtime benchmark: step time vs the raw DAQP solve of the same QPs, and torque jumps.

Plain script::

    python benchmarks/bench_runtime.py            # 50,000 steps
    python benchmarks/bench_runtime.py --quick    # 10,000
    python benchmarks/bench_runtime.py --bank bank.h5 [--mode moves]
    python benchmarks/bench_runtime.py --box      # synthetic bank without the rotor rows

Prints a table, then one JSON line.

Bank: ``--bank`` or, by default, a synthetic paper-like bank built here (10 x 10 grid over
roll, pitch in +-60 deg, J = diag(0.021, 0.023, 0.032) kg m^2, Ts = 4 ms, N = 5,
Q = P = diag(10, 10, 10, 150, 150, 150), R = I; controllers = blocks of 2 roll x 4 pitch
grid points, 15 of them, as the paper's M' = 15). Torque limits: the rotor polytope of the
paper vehicle with a realistic kQ (``examples/tuned.toml``: 4 rows per input, 20 general
rows per QP) inside its per-axis extent |tau| <= [1.345, 1.345, 0.102] N m; with ``--box``
the box |tau| <= 0.72 N m roll/pitch, 0.2 yaw alone.

Mode (``--mode``): the soft-switching mode of the timed controllers; default the bank's
when the C library runs it (:func:`bankc.export.constants.exportable_modes`), else
"moves" (a switch step solves the source's and the target's stored QPs and blends their
first moves). Every mode the Python runtime has may be chosen.

Timing (one run, interleaved in blocks of 500 steps so machine load hits all alike):

* ``step``: ``MMPC.step`` wall time (bankc's own solver), every step of a trajectory that
  sweeps roll and pitch across controller borders; ``steady`` and ``switch``: its steps
  outside and inside a soft switch (``StepResult.switching``);
* ``raw solve``: ``daqp.Model.update`` + ``solve`` of exactly the QPs those steps solved,
  rebuilt from the workspaces (:class:`RawReplay`: H of each controller's QP, f = -H V_free
  with V_free = K e0, the rows in the runtime's order, the step's bounds), replayed on
  separate warm-started workspaces, one per controller (and one for blended QPs); a switch
  step of mode "moves" replays both of its QPs;
* ``floor``: one numpy matrix-vector product ``K.dot(e0, out=v)``, the unconstrained plan
  every step computes, the least a step must do;
* ``thrust``: ``MMPC.step(x, x_ref, thrust)`` of a second controller on the same states with
  a collective thrust that changes every step (hover x (1 + 0.3 sin), so the rotor rows'
  bounds are recomputed on every step: the worst case), and of a third with that thrust
  held over 5 steps, as a 50 Hz position loop above the 250 Hz attitude loop gives it (the
  paper's cascade, PX4's rates and ``bankc.sim``'s); the cost of the argument is the
  difference of the medians (target: <= 1 us). A fourth controller gets a thrust that also
  changes every step but only by 1e-9 relative (hover x (1 +- 1e-9)): the same bounds path
  runs every step while the QPs stay the ones of ``step``, so its cost is the argument's own
  overhead; the rest of the +-30 % run's cost is the solver's extra work on constraints that
  really moved (its mean iteration count is printed beside). Where a bank's steps are
  bimodal the difference of two medians moves with the slow mode's share; the median of the
  per-step differences (the same state with and without the thrust) and the difference of
  the steady-step medians are printed beside it.

Targets: step median <= 20 us and <= 4x the raw solve's; switch-step median <= 60 us and
<= 2x the steady-step median of the same run; the thrust argument <= 1 us.

Wall times on a shared machine are noisy: read the medians and the ratios measured in this
run; iteration counts are the exact regression signal.

Torque jumps: a scripted roll sweep (a roll ramp tracked with small constant errors) crosses
several controller borders; the largest ``|u_k - u_{k-1}|_inf`` at switch instants, over the
N steps of each switch, and elsewhere, for lambda in {0, 0.5} and every switching mode.
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import platform
import sys
import time

import numpy as np

J = np.diag([0.021, 0.023, 0.032])
TS, N = 0.004, 5
Q = np.diag([10.0, 10.0, 10.0, 150.0, 150.0, 150.0])
R = np.eye(3)
U_MAX = np.array([0.72, 0.72, 0.2])
_INF = 1e30  # the solvers' infinity
BLOCK = 500  # steps per interleaved block


def synthetic_bank(lam=0.5, mode="moves", box=False):
    """Paper-like bank (see module docstring), condensed by the compiler's condense stage."""
    from pathlib import Path

    from bankc.compile.condense import condense
    from bankc.compile.config import load_config
    from bankc.compile.linearize import linearize
    from bankc.runtime import Bank

    n_roll = n_pitch = 10
    roll = np.deg2rad(np.linspace(-60.0, 60.0, n_roll))
    pitch = np.deg2rad(np.linspace(-60.0, 60.0, n_pitch))
    rr, pp = np.meshgrid(roll, pitch, indexing="ij")
    ops = np.column_stack([rr.ravel(), pp.ravel()])
    lin = linearize(ops, J, TS)
    block = {}
    assignment = np.empty(ops.shape[0], dtype=np.int64)
    for i in range(n_roll):
        for j in range(n_pitch):
            g = block.setdefault((i // 2, min(j // 4, 2)), len(block))
            assignment[i * n_pitch + j] = g
    reps = np.array([np.flatnonzero(assignment == g)[0] for g in range(len(block))])
    vehicle = load_config(Path(__file__).resolve().parents[1] / "examples" / "tuned.toml").vehicle
    if box:
        u_max, rows = U_MAX, {}
    else:
        G, lo, hi = vehicle.torque_polytope()
        u_max, rows = vehicle.torque_limits(), dict(input_rows=G, input_min=lo, input_max=hi)
    c = condense(lin.A, lin.B, reps, assignment, horizon=N, Q=Q, R=R, P=Q, u_max=u_max,
                 sample_time=TS, **rows)
    return Bank(operating_points=ops, envelope_kind="grid", roll_values=roll, pitch_values=pitch,
                roll_periodic=False, sample_time=TS, representatives=reps, assignment=assignment,
                horizon=N, A=c.A, B=c.B, Q=c.Q, R=c.R, P=c.P, Phi=c.Phi, Gamma=c.Gamma, H=c.H,
                F=c.F, K0=c.K0, u_min=c.u_min, u_max=c.u_max, input_rows=c.input_rows,
                model_A=lin.A, model_B=lin.B, inertia=J, health_spectral_radius=c.health_spectral_radius,
                health_time_constant=c.health_time_constant, health_own_time_constant=c.health_own_time_constant,
                input_min=c.input_min, input_max=c.input_max, state_rows=c.state_rows,
                state_min=c.state_min, state_max=c.state_max, lam=lam, mode=mode, hysteresis=0.0,
                mass=vehicle.mass, arm_length=vehicle.arm_length, k_thrust=vehicle.k_thrust,
                k_torque=vehicle.k_torque, rotor_speed_min=vehicle.rotor_speed_min,
                rotor_speed_max=vehicle.rotor_speed_max, input_limits="fixed" if box else "rotor")


def trajectory(steps: int, seed: int = 0):
    """Roll and pitch sweeping the envelope (many controller borders), with references ahead."""
    t = np.arange(steps) * TS
    rng = np.random.default_rng(seed)
    roll = np.deg2rad(55.0) * np.sin(2 * np.pi * t / 3.0)
    pitch = np.deg2rad(50.0) * np.sin(2 * np.pi * t / 4.1 + 0.5)
    x = np.zeros((steps, 6))
    x[:, 0], x[:, 1] = roll, pitch
    x[:, 2] = 0.3 * np.sin(t)
    x[:, 3] = np.gradient(roll, TS)
    x[:, 4] = np.gradient(pitch, TS)
    x[:, 3:] += rng.normal(0.0, 0.02, (steps, 3))
    ref = np.zeros((steps, 3))
    ref[:, 0] = np.deg2rad(55.0) * np.sin(2 * np.pi * (t + 0.05) / 3.0)
    ref[:, 1] = np.deg2rad(50.0) * np.sin(2 * np.pi * (t + 0.05) / 4.1 + 0.5)
    return x, ref


def default_mode(bank) -> str:
    """The bank's switching mode when the C library runs it, else "moves"."""
    from bankc.export.constants import exportable_modes

    return bank.mode if bank.mode in exportable_modes(bank) else "moves"


class RawReplay:
    """DAQP (``daqp.Model``, warm-started) on the QPs an ``MMPC`` step solved.

    Each controller's QP is the one its workspace holds: H of ``ControllerWorkspace.qp``,
    f = -H V_free with V_free = K e0, the rows of :func:`bankc.runtime.qp.qp_rows` (3 NB
    simple bounds, the input rows on every block, the state rows scaled to unit norm) and
    the bounds of the step. A blended QP (modes "weights"/"models" with blending) replays
    with the blend workspace's H and rows and f = F e0 of its condensation (eq. 8).

    Parameters
    ----------
    ctl : MMPC
        The controller whose steps are replayed (Python backend, bankc's solver).
    """

    def __init__(self, ctl):
        st = ctl.settings
        self.ctl, self.n, self.nc, self.m = ctl, 3 * st.n_blocks, st.nc, st.n_rows
        self.rows = {c: self._rows(w.qp.solver) for c, w in enumerate(ctl.workspaces)}
        self.models = {c: self._model(w.qp.solver.H, self.rows[c][0]) for c, w in enumerate(ctl.workspaces)}
        if ctl.blend is not None:
            self.models["blend"] = self._model(ctl.blend.qp.solver.H, self.rows[0][0])

    def _rows(self, solver):
        """(A, scale) of a bankc QP workspace: its general rows, the state rows scaled."""
        from bankc.runtime.qp import qp_rows

        S = solver.rows[self.m - self.nc:] if self.nc else None
        return qp_rows(self.ctl.settings.n_blocks, self.ctl.bank.input_rows, S)

    def _model(self, H, A):
        import daqp

        model = daqp.Model()
        model.setup(np.array(H), np.zeros(self.n), A, np.full(self.m, _INF), np.full(self.m, -_INF),
                    np.zeros(self.m, dtype=np.intc))
        return model

    def record(self, res) -> list:
        """The QPs the step of ``res`` solved, as (workspace key, H or None, A or None, f, lower,
        upper) each (copies; not timed)."""
        ctl, st, ss = self.ctl, self.ctl.settings, self.ctl.state
        if res.solver_status == "not solved":
            return []
        c, e = res.controller, ss.e
        if res.switching and st.blend:
            b = ctl.blend
            A, scale = self._rows(b.qp.solver)
            return [self._qp("blend", b.qp.solver.H.copy(), A if self.nc else None, scale, b.cond.F @ e,
                             ss.lower, ss.upper)]
        keys = (c, ctl._switch.source) if res.switching and st.first_moves else (c,)
        out = []
        for key in keys:
            w = ctl.workspaces[key]
            lo, hi = ss.lower.copy(), ss.upper.copy()
            if self.nc:  # this controller's state rows' bounds, as MMPC._solve_qp sets them
                crow = w.Phi_rows @ e + ss.xref[st.state_comp]
                hi[self.m - self.nc:] = st.state_max - crow
                lo[self.m - self.nc:] = st.state_min - crow
            out.append(self._qp(key, None, None, self.rows[key][1], -(w.qp.solver.H @ (w.K @ e)), lo, hi))
        return out

    def _qp(self, key, H, A, scale, f, lo, hi):
        lo, hi = np.array(lo), np.array(hi)
        if self.nc:
            lo[self.m - self.nc:] *= scale
            hi[self.m - self.nc:] *= scale
        return (self.models[key], H, A, np.ascontiguousarray(f), np.clip(lo, -_INF, _INF),
                np.clip(hi, -_INF, _INF))

    @staticmethod
    def solve(qps, pc=time.perf_counter_ns):
        """Wall time (ns) of update + solve of the recorded QPs of one step; their iterations."""
        it = 0
        t0 = pc()
        for model, H, A, f, lo, hi in qps:
            if H is None:
                model.update(f=f, bupper=hi, blower=lo)
            elif A is None:
                model.update(H=H, f=f, bupper=hi, blower=lo)
            else:
                model.update(H=H, A=A, f=f, bupper=hi, blower=lo)
            it += model.solve()[3]["iterations"]
        return pc() - t0, it


def timed_run(bank, steps: int, mode: str, block: int = BLOCK):
    """Step, raw solve of the same QPs, the thrust variants and the floor, interleaved by blocks.

    Returns a dict of arrays of length ``steps``: times in us (``step``, ``raw``, ``floor``,
    ``thrust``, ``thrust50``, ``tiny``), ``switching`` and ``starts`` flags, iteration counts."""
    from bankc.runtime import MMPC

    ctl = MMPC(bank, mode=mode)
    ctl_thrust, ctl_thrust50, ctl_tiny = (MMPC(bank, mode=mode) for _ in range(3))
    replay = RawReplay(ctl)
    x, ref = trajectory(steps)
    thrusts = (bank.hover_thrust * (1.0 + 0.3 * np.sin(np.arange(steps) * TS * 2 * np.pi / 1.7))).tolist()
    thrusts50 = [thrusts[k - k % 5] for k in range(steps)]
    tiny = (bank.hover_thrust * (1.0 + 1e-9 * (-1.0) ** np.arange(steps))).tolist()
    out = {k: np.empty(steps) for k in ("step", "raw", "floor", "thrust", "thrust50", "tiny")}
    for k in ("iterations", "raw_iterations", "thrust_iterations", "controller"):
        out[k] = np.zeros(steps, np.int64)
    switching, starts = np.zeros(steps, bool), np.zeros(steps, bool)
    K0, e0, v0 = ctl.workspaces[0].K, np.zeros(6), np.zeros(3 * bank.n_blocks)
    rec = [None] * block
    pc = time.perf_counter_ns
    t_step, t_raw, t_floor = out["step"], out["raw"], out["floor"]
    gc_was = gc.isenabled()
    gc.disable()
    try:
        prev_c = -1
        for b0 in range(0, steps, block):
            b1 = min(b0 + block, steps)
            for k in range(b0, b1):
                xk, rk = x[k], ref[k]
                t0 = pc()
                res = ctl.step(xk, rk)
                t_step[k] = pc() - t0
                rec[k - b0] = replay.record(res)  # outside the timed region
                switching[k], out["iterations"][k], out["controller"][k] = (res.switching, res.iterations,
                                                                            res.controller)
                starts[k] = prev_c >= 0 and res.controller != prev_c
                prev_c = res.controller
            for k in range(b0, b1):
                t_raw[k], out["raw_iterations"][k] = replay.solve(rec[k - b0])
            for name, ctl_t, T in (("thrust", ctl_thrust, thrusts), ("thrust50", ctl_thrust50, thrusts50),
                                   ("tiny", ctl_tiny, tiny)):
                t_t = out[name]
                for k in range(b0, b1):
                    xk, rk, Tk = x[k], ref[k], T[k]
                    t0 = pc()
                    res = ctl_t.step(xk, rk, Tk)
                    t_t[k] = pc() - t0
                    if name == "thrust":
                        out["thrust_iterations"][k] = res.iterations
            for k in range(b0, b1):
                e0[:3], e0[3:] = x[k, :3] - ref[k], x[k, 3:]
                t0 = pc()
                K0.dot(e0, out=v0)
                t_floor[k] = pc() - t0
    finally:
        if gc_was:
            gc.enable()
    for k in ("step", "raw", "floor", "thrust", "thrust50", "tiny"):
        out[k] /= 1e3
    out["switching"], out["starts"] = switching, starts
    return out


def summary(r: dict) -> dict:
    """Medians, p99 and ratios of one :func:`timed_run` (times in us)."""
    sw, step, raw = r["switching"], r["step"], r["raw"]
    med = lambda a: float(np.median(a)) if a.size else math.nan  # noqa: E731
    p99 = lambda a: float(np.percentile(a, 99)) if a.size else math.nan  # noqa: E731
    steady, switch = med(step[~sw]), med(step[sw])
    return dict(
        steps=int(step.size), switch_steps=int(sw.sum()), switch_starts=int(r["starts"].sum()),
        step_median_us=med(step), step_p99_us=p99(step),
        raw_median_us=med(raw), raw_p99_us=p99(raw), floor_median_us=med(r["floor"]),
        ratio_step_to_raw=med(step) / med(raw),
        steady_step_median_us=steady, steady_step_p99_us=p99(step[~sw]),
        switch_step_median_us=switch, switch_step_p99_us=p99(step[sw]),
        ratio_switch_to_steady=switch / steady,
        steady_raw_median_us=med(raw[~sw]), switch_raw_median_us=med(raw[sw]),
        thrust_step_median_us=med(r["thrust"]),
        thrust_cost_us=med(r["thrust"]) - med(step),
        thrust50_step_median_us=med(r["thrust50"]),
        thrust50_cost_us=med(r["thrust50"]) - med(step),
        thrust_overhead_us=med(r["tiny"]) - med(step),
        thrust_paired_us=med(r["thrust"] - step),
        thrust_steady_cost_us=med(r["thrust"][~sw]) - steady,
        thrust_iterations_mean=float(r["thrust_iterations"].mean()),
        iterations_mean=float(r["iterations"].mean()), iterations_max=int(r["iterations"].max()),
        raw_iterations_mean=float(r["raw_iterations"].mean()),
    )


def lmpc_median(bank, steps: int) -> float:
    from bankc.runtime import LMPC

    ctl = LMPC(bank)
    x, ref = trajectory(steps)
    pc = time.perf_counter_ns
    t = np.empty(steps)
    for k in range(steps):
        t0 = pc()
        ctl.step(x[k], ref[k])
        t[k] = pc() - t0
    return float(np.median(t) / 1e3)


#: The tracking error of the torque-jump sweep, x - x_ref (rad, rad/s), before scaling.
SWEEP_ERROR = np.array([-0.1, 0.05, 0.0, 0.02, 0.02, 0.0])


def sweep_error_scale(bank, margin: float = 0.5) -> float:
    """The factor (<= 1) on :data:`SWEEP_ERROR` that keeps every controller's unconstrained
    first move K0 e within ``margin`` of the box and of the input rows' stored bounds: the
    sweep's torques then stay inside the bounds, so a jump is the switch's, not a saturation's."""
    u = np.einsum("cij,j->ci", bank.K0, SWEEP_ERROR)  # (Mr, 3) N*m
    with np.errstate(divide="ignore"):
        room = np.min(np.where(u > 0, bank.u_max / u, np.where(u < 0, bank.u_min / u, np.inf)))
        if bank.input_rows.size:
            g = u @ bank.input_rows.T  # (Mr, ni)
            room = min(room, np.min(np.where(g > 0, bank.input_max / g,
                                             np.where(g < 0, bank.input_min / g, np.inf))))
    return float(min(1.0, margin * room))


def torque_jumps(bank, sweep_steps: int = 1500):
    """Largest |du|_inf at switch instants / during switches / elsewhere on a roll sweep,
    tracked with the error :data:`SWEEP_ERROR` x :func:`sweep_error_scale`."""
    from bankc.runtime import MMPC
    from bankc.runtime.bank import SWITCHING_MODES

    out = []
    t = np.arange(sweep_steps) * TS
    roll_rate = np.deg2rad(110.0) / (sweep_steps * TS)  # -55 -> +55 deg
    e = SWEEP_ERROR * sweep_error_scale(bank)
    for mode in SWITCHING_MODES:
        for lam in (0.0, 0.5):
            ctl = MMPC(bank, lam=lam, mode=mode)
            n = ctl.horizon
            prev_u, prev_c, left = None, -1, 0
            jump_at, jump_during, jump_else, n_sw, u_abs = 0.0, 0.0, 0.0, 0, 0.0
            for k in range(sweep_steps):
                roll = np.deg2rad(-55.0) + roll_rate * t[k]
                # tracking a roll ramp: small errors, so the torques stay inside the bounds
                x = np.array([roll, 0.0, 0.0, roll_rate, 0.0, 0.0]) + e
                res = ctl.step(x, [roll, 0.0, 0.0, roll_rate, 0.0, 0.0])
                if prev_u is not None:
                    du = float(np.max(np.abs(res.u - prev_u)))
                    if res.controller != prev_c:
                        jump_at, left, n_sw = max(jump_at, du), n, n_sw + 1
                    elif left > 0:
                        jump_during = max(jump_during, du)
                    else:
                        jump_else = max(jump_else, du)
                left -= 1
                prev_u, prev_c = res.u, res.controller
                u_abs = max(u_abs, float(np.max(np.abs(res.u))))
            out.append(dict(mode=mode, lam=lam, switches=n_sw, jump_at_switch=jump_at,
                            jump_during_switch=jump_during, jump_elsewhere=jump_else,
                            largest_torque=u_abs))
    return out


def targets_of(m: dict) -> dict:
    """The flight step's targets (module docstring) on one :func:`summary`."""
    return {
        "median_step_le_20us": m["step_median_us"] <= 20.0,
        "median_step_le_4x_raw": m["ratio_step_to_raw"] <= 4.0,
        "median_switch_step_le_60us": m["switch_step_median_us"] <= 60.0,
        "median_switch_step_le_2x_steady": m["ratio_switch_to_steady"] <= 2.0,
        "thrust_cost_le_1us_every_step": m["thrust_cost_us"] <= 1.0,
        "thrust_cost_le_1us_at_50Hz": m["thrust50_cost_us"] <= 1.0,
        "thrust_overhead_le_1us": m["thrust_overhead_us"] <= 1.0,
    }


def main(argv=None) -> int:
    from bankc.runtime.bank import SWITCHING_MODES

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="10,000 steps instead of 50,000")
    ap.add_argument("--bank", help="bank file (default: the synthetic paper-like bank)")
    ap.add_argument("--mode", choices=SWITCHING_MODES,
                    help="soft-switching mode (default: the bank's when the C library runs it, else moves)")
    ap.add_argument("--box", action="store_true",
                    help="synthetic bank with the torque box alone (no rotor rows)")
    args = ap.parse_args(argv)
    steps = 10_000 if args.quick else 50_000

    if args.bank:
        from bankc.runtime import load_bank

        bank, label = load_bank(args.bank), args.bank
    else:
        bank = synthetic_bank(box=args.box)
        label = ("synthetic 10x10 grid, 15 controllers, "
                 + ("torque box only" if args.box else "rotor polytope (4 rows per input)"))
    mode = args.mode or default_mode(bank)

    m = summary(timed_run(bank, steps, mode))
    results = {mode: m}
    lmpc = lmpc_median(bank, steps)
    jumps = torque_jumps(bank)

    print(f"bank: {label}; mode {mode}; N = {bank.horizon}, {bank.n_blocks} blocks "
          f"({3 * bank.n_blocks} QP variables), {bank.n_controllers} controllers; {steps} steps; "
          f"python {platform.python_version()}, numpy {np.__version__}")
    print()
    hdr = (f"{'mode':8s} {'step med':>9s} {'step p99':>9s} {'raw med':>8s} {'floor':>6s} "
           f"{'step/raw':>8s} {'steady':>7s} {'switch med':>10s} {'switch p99':>10s} "
           f"{'sw/steady':>9s} {'#switch':>7s} {'iters':>6s}")
    print(hdr + "   (us)")
    for name, m in results.items():
        print(f"{name:8s} {m['step_median_us']:9.2f} {m['step_p99_us']:9.2f} {m['raw_median_us']:8.2f} "
              f"{m['floor_median_us']:6.2f} {m['ratio_step_to_raw']:8.2f} "
              f"{m['steady_step_median_us']:7.2f} {m['switch_step_median_us']:10.2f} "
              f"{m['switch_step_p99_us']:10.2f} {m['ratio_switch_to_steady']:9.2f} "
              f"{m['switch_steps']:7d} {m['iterations_mean']:6.2f}")
        print(f"{name}: raw DAQP solve of the same QPs: steady {m['steady_raw_median_us']:.2f} us, "
              f"switch {m['switch_raw_median_us']:.2f} us; DAQP iterations per step "
              f"{m['raw_iterations_mean']:.2f}")
    print(f"LMPC step median: {lmpc:.2f} us")
    for name, m in results.items():
        print(f"{name}: thrust changing every step: step median {m['thrust_step_median_us']:.2f} us, "
              f"the argument costs {m['thrust_cost_us']:+.2f} us; at 50 Hz (every 5th step): "
              f"{m['thrust50_step_median_us']:.2f} us, costs {m['thrust50_cost_us']:+.2f} us")
        print(f"{name}: of which the argument's own overhead (bounds moved by 1e-9 every step, same QPs): "
              f"{m['thrust_overhead_us']:+.2f} us; solver iterations per step {m['thrust_iterations_mean']:.2f} "
              f"with the +-30 % thrust, {m['iterations_mean']:.2f} without")
        print(f"{name}: the same every-step cost as the median of the per-step differences (same states, "
              f"paired): {m['thrust_paired_us']:+.2f} us; between the medians of the steps outside a "
              f"switch: {m['thrust_steady_cost_us']:+.2f} us")
    print()
    print(f"{'mode':8s} {'lambda':>6s} {'switches':>8s} {'|du| at switch':>14s} "
          f"{'|du| during':>11s} {'|du| elsewhere':>14s} {'max |u|':>8s}   (N m, max over the sweep; "
          f"tracking error x {sweep_error_scale(bank):.3g})")
    for j in jumps:
        print(f"{j['mode']:8s} {j['lam']:6.1f} {j['switches']:8d} {j['jump_at_switch']:14.5f} "
              f"{j['jump_during_switch']:11.5f} {j['jump_elsewhere']:14.5f} {j['largest_torque']:8.4f}")
    targets = targets_of(results[mode])
    print()
    print("targets: " + ", ".join(f"{k}={'yes' if v else 'NO'}" for k, v in targets.items()))
    print(json.dumps({"benchmark": "bench_runtime", "bank": label, "mode": mode, "steps": steps,
                      "modes": results, "lmpc_step_median_us": lmpc, "torque_jumps": jumps,
                      "sweep_error_scale": sweep_error_scale(bank),
                      "targets": targets, "python": platform.python_version(),
                      "numpy": np.__version__}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
