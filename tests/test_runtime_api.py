"""The public API (pinned), the light import, LMPC, reset, and no allocation in the loop."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import tracemalloc

import numpy as np
import pytest

import bankc.runtime
from bankc.compile.write import write_bank
from bankc.runtime import LMPC, MMPC, Status, StepResult, hover_controller

from helpers.banks import bank_values, make_bank

PUBLIC = {
    "bankc.runtime": ["ACTIVESET_STATUS", "Bank", "BankVersionWarning", "CLARABEL_STATUS", "DAQP_STATUS",
                      "LMPC", "MMPC", "Status", "StepResult", "alpha_schedule", "hover_controller",
                      "load_bank"],
    "bankc.runtime.read": ["Bank", "load_bank", "load_bank_signed", "as_bank", "BankVersionWarning",
                           "MAX_DATASET_BYTES", "MAX_TOTAL_BYTES", "MAX_DEPTH", "MAX_OBJECTS", "SWITCHING_MODES"],
    "bankc.runtime.selector": ["Selector"],
    "bankc.runtime.softswitch": ["alpha_schedule", "SoftSwitch", "FirstMoveSwitch"],
    "bankc.runtime.qp": ["ACTIVESET_STATUS", "DAQP_STATUS", "CLARABEL_STATUS", "BankcQP", "DaqpQP",
                         "ClarabelQP", "make_qp", "SOLVERS"],
    "bankc.runtime.activeset": ["ActiveSetQP", "ACTIVESET_STATUS", "DEFAULT_SETTINGS", "SINGLE_SETTINGS",
                                "EXIT_OPTIMAL", "EXIT_INFEASIBLE", "EXIT_ITERLIMIT", "EXIT_NUMERICAL"],
    "bankc.runtime.controller": ["MMPC", "LMPC", "StepResult", "hover_controller"],
    "bankc.runtime.trust": ["Signature", "trusted_keys", "fingerprint", "check_signature", "signed_fields",
                            "key_file"],
    "bankc.runtime.ed25519": ["key_problem", "scalar_problem", "P", "L"],
    "bankc.runtime.workspace": ["Settings", "ControllerWorkspace", "BlendWorkspace", "StepState",
                                "check_options"],
}


@pytest.mark.parametrize("module", sorted(PUBLIC))
def test_public_api_is_pinned(module):
    mod = sys.modules.get(module) or __import__(module, fromlist=["_"])
    assert list(mod.__all__) == PUBLIC[module]
    for name in mod.__all__:
        assert hasattr(mod, name), name


def test_result_status_and_controller_surface_is_pinned():
    assert StepResult._fields == ("u", "controller", "switching", "status", "iterations",
                                  "grid_point", "in_envelope", "solver_status")
    assert [(s.name, int(s)) for s in Status] == [
        ("OK", 0), ("OUTSIDE_ENVELOPE", 1), ("FALLBACK_PLAN", 2), ("FALLBACK_GAIN", 3),
        ("INVALID_INPUT", 4), ("THRUST_OUT_OF_RANGE", 5), ("NEAR_SINGULARITY", 6)]
    public = sorted(n for n in dir(MMPC) if not n.startswith("_"))
    assert public == ["active_controller", "horizon", "hysteresis", "lam", "mode", "n_controllers",
                      "reset", "solver", "step", "steps"]


def test_importing_and_flying_the_runtime_stays_light(tmp_path):
    path = write_bank(tmp_path / "b.h5", bank_values(pitch_bounds=(-0.9, 0.9), mode="models",
                                                     mixer=True))
    code = textwrap.dedent(f"""
        import sys
        import bankc.runtime as rt
        bank = rt.load_bank({str(path)!r})
        for solver in ("daqp", "clarabel"):
            ctl = rt.MMPC(bank, solver=solver)
            for k in range(20):
                ctl.step([-3.0 + 0.3 * k, 0.1, 0.0, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0])
        rt.LMPC(bank).step([0.0] * 6, [0.0] * 3)
        heavy = sorted(m for m in ("cvxpy", "scipy", "control", "typer", "matplotlib", "casadi")
                       if m in sys.modules)
        print(heavy)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_lmpc_uses_the_hover_controller_everywhere():
    bank = make_bank()
    c = hover_controller(bank)
    lmpc, mmpc = LMPC(bank), MMPC(bank)
    assert lmpc.source_controller == c and lmpc.n_controllers == 1
    level = np.array([0.01, -0.01, 0.0, 0.2, -0.1, 0.0])
    a, b = lmpc.step(level, [0.0, 0.0, 0.0]), mmpc.step(level, [0.0, 0.0, 0.0])
    assert b.controller == c and a.controller == 0
    np.testing.assert_allclose(a.u, b.u, atol=1e-12)  # same model at hover
    differs = 0
    for k in range(40):
        x = np.array([-3.0 + 0.15 * k, 0.5, 0.0, 0.05, 0.05, 0.0])
        a, b = lmpc.step(x, [x[0], 0.3, 0.0]), mmpc.step(x, [x[0], 0.3, 0.0])
        assert a.controller == 0 and not a.switching
        differs += not np.allclose(a.u, b.u, atol=1e-9)
    assert differs > 20  # away from hover the single model is another controller
    assert LMPC(bank, controller=3).step(level, [0.0, 0.0, 0.0]).controller == 0


def test_reset_forgets_the_past():
    bank = make_bank(mode="models")
    ctl = MMPC(bank)
    for k in range(7):
        ctl.step([-3.0 + 0.5 * k, 0.2, 0.0, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0])
    ctl.reset()
    assert ctl.steps == 0 and ctl.active_controller == -1
    fresh = MMPC(bank)
    for k in range(7):
        x = [0.3 * k, -0.2, 0.0, 0.0, 0.1, 0.0]
        a, b = ctl.step(x, [0.0, 0.0, 0.0]), fresh.step(x, [0.0, 0.0, 0.0])
        assert (a.controller, a.switching, a.status) == (b.controller, b.switching, b.status)
        np.testing.assert_allclose(a.u, b.u, atol=1e-12)


def test_bank_type_is_checked():
    with pytest.raises(TypeError):
        MMPC({"not": "a bank"})


@pytest.mark.parametrize("mode,q_scale", [("weights", None), ("moves", [1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 1.0, 2.0, 1.0])])
def test_step_allocates_no_matrices(mode, q_scale):
    """Steady state and switch steps: the peak of new memory per step is what the solver's
    vectors (15 variables, 40 rows), the torque and the result tuple take. Building one
    15 x 15 matrix (1.8 kB) on top of that would exceed 3 kB. (Mode "weights" with the
    same weights everywhere solves the target's own QP; the paper's blended QPs, mode
    "models" or per-controller weights, condense and factorize anew in every switch step.)"""
    bank = make_bank(mode=mode, Q_scale=q_scale, pitch_bounds=(-1.2, 1.2), mixer=True)  # state, rotor rows
    ctl = MMPC(bank)
    xs = [np.array([-3.0 + 0.05 * k, 0.1, 0.0, 0.1, 0.0, 0.0]) for k in range(200)]
    ref = np.zeros(3)
    for x in xs[:20]:
        ctl.step(x, ref)
    peaks, switched = [], 0
    tracemalloc.start()
    try:
        for x in xs[20:]:
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
            res = ctl.step(x, ref)
            peaks.append(tracemalloc.get_traced_memory()[1] - base)
            switched += res.switching
            del res
    finally:
        tracemalloc.stop()
    assert switched > 10
    assert max(peaks) < 3000, max(peaks)


def test_package_docstring_draws_the_chain():
    doc = bankc.runtime.__doc__
    for stage in ("read.py", "selector.py", "softswitch.py", "qp.py", "controller.py"):
        assert stage in doc


def test_the_field_lists_are_the_layout_s():
    """format.LAYOUT names every field: the compiler's Controllers holds exactly the
    /controllers elements it computes, the runtime's Bank exactly the items with a field
    (plus its provenance of the file), so writer, reader and types cannot drift apart."""
    from dataclasses import fields

    from bankc import format as fmt
    from bankc.compile.condense import Controllers
    from bankc.runtime import Bank

    want = [it.field for it in fmt.LAYOUT if it.path.startswith("/controllers") and it.field != "input_limits"]
    assert sorted(f.name for f in fields(Controllers)) == sorted(want)
    extra = {"file", "format_version", "content_digest", "values", "unknown"}
    assert sorted(f.name for f in fields(Bank) if f.name not in extra) == sorted(fmt.BY_FIELD)
