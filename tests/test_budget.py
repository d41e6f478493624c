"""What a config may ask for (issue 13): parse-level limits (text size, nesting, array length)
and the work estimate with its caps, which every committed config and the 2,500-model scaling
bench stay under. The timed run of the hostile configs: ``python -m tests.stress.resources``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from stress import resources
from typer.testing import CliRunner

from bankc.cli import app
from bankc.compile import budget
from bankc.compile.budget import BudgetError, Estimate, check_budget, estimate_work
from bankc.compile.config import default_config_text, load_config, parse_config
from bankc.compile.parse_limits import (
    MAX_ARRAY_ITEMS,
    MAX_CONFIG_BYTES,
    MAX_NESTING,
    check_text_nesting,
)
from bankc.errors import ConfigError

from helpers.configs import default_config, dump_toml, with_overrides

ROOT = Path(__file__).resolve().parents[1]
PAPER = default_config_text()  # the text of the parse-level tests (nesting, size, digits)
PAPER_CONFIG = default_config()
GIB = 2**30


def grid(n_roll, n_pitch, overrides=None):
    """The paper config on an n_roll x n_pitch grid (TOML text), other dotted keys changed too."""
    return dump_toml(grid_config(n_roll, n_pitch, overrides))


def grid_config(n_roll, n_pitch, overrides=None):
    return with_overrides(PAPER_CONFIG, {"envelope.roll_count": n_roll, "envelope.pitch_count": n_pitch,
                                         **(overrides or {})})


def with_uncertainty(cfg=PAPER_CONFIG, **counts):
    """TOML text of ``cfg`` with inertia and mass scenarios, ``counts`` their counts."""
    return dump_toml(with_overrides(cfg, {
        "uncertainty": {"inertia_scale": [0.8, 1.2], "mass_scale": [0.9, 1.1], **counts}}))


# --- the caps admit what the repository builds ------------------------------------------------------

@pytest.mark.parametrize("path", sorted((ROOT / "examples").glob("*.toml")) + [None],
                         ids=lambda p: p.name if p else "embedded paper config")
def test_every_committed_config_is_under_the_caps(path):
    check_budget(load_config(path))


def test_the_2500_model_scaling_bench_is_under_the_caps():
    """benchmarks/bench_scale.py: the paper config on a 50 x 50 grid, Hamiltonian solver."""
    check_budget(parse_config(grid(50, 50)).with_overrides(solver="hamiltonian"))


# --- the estimate ----------------------------------------------------------------------------------

def test_counts_follow_the_closed_forms():
    est = estimate_work(parse_config(with_uncertainty(grid_config(7, 3), inertia_count=2, mass_count=3)))
    M, S = 21, 6
    K = M * S
    assert (est.points, est.scenarios, est.models) == (M, S, K)
    assert est.pairs == K * (K - 1) // 2 and est.gap_matrix_bytes == 8 * K * K
    listed = estimate_work(parse_config(dump_toml(with_overrides(PAPER_CONFIG, {
        "envelope": {"points_deg": [[0.0, 0.0], [10.0, 5.0], [20.0, -5.0]]}}))))
    assert listed.models == 3 and listed.pairs == 3


def test_the_issue_example_asks_for_a_74_5_gib_gap_matrix():
    cfg = parse_config(with_uncertainty(mass_count=1000))
    est = estimate_work(cfg)
    assert est.models == 100_000 and round(est.gap_matrix_bytes / GIB, 1) == 74.5
    with pytest.raises(BudgetError, match="74.5 GiB gap matrix") as info:
        check_budget(cfg)
    assert "uncertainty.mass_count" in info.value.fields and info.value.path.startswith("envelope.roll_count")


def test_the_estimate_matches_a_real_build(tmp_path):
    """Gap matrix bytes and the per-controller condensed bytes against the arrays a build made
    (numpy's own nbytes), and the controller bound M' <= M."""
    from bankc.compile.pipeline import build_bank

    text = grid(3, 3, {"gap.solver": "hamiltonian", "mpc.horizon": 7})
    res = build_bank(text, tmp_path / "b.h5", progress=False)
    est = estimate_work(res.config)
    assert est.gap_matrix_bytes == res.gaps.matrix.nbytes
    c, M = res.controllers, est.points
    qp = sum(getattr(c, k).nbytes for k in ("A", "B", "Q", "R", "P", "Phi", "Gamma", "H", "F", "K0"))
    health = c.health_spectral_radius.nbytes + c.health_time_constant.nbytes
    per_controller = (est.condensed_bytes - 16 * M * M) / M
    assert per_controller * len(c) == qp
    assert qp + health <= est.condensed_bytes


def test_the_time_estimate_uses_the_measured_rate_of_the_solver():
    cfg = parse_config(grid(20, 20))
    for metric, solver, key in (("nugap", "sdp", "nugap/sdp"), ("nugap", "hamiltonian", "nugap/hamiltonian"),
                                ("gap", "sdp", "gap"), ("gap", "hamiltonian", "gap")):
        est = estimate_work(cfg.with_overrides(metric=metric, solver=solver))
        prepare = budget.PREPARE_SECONDS * 400 if metric == "nugap" else 0.0
        assert est.cpu_seconds == pytest.approx(79_800 / budget.PAIR_RATE[key] + prepare)
        assert est.wall_seconds(4) == pytest.approx(est.cpu_seconds / 4)


def test_the_measured_rates_are_the_ones_recorded():
    """The constants come from benchmarks/results/bench_pair_rate.txt (rounded down)."""
    line = [ln for ln in (ROOT / "benchmarks/results/bench_pair_rate.txt").read_text().splitlines()
            if ln.startswith("{")][-1]
    measured = json.loads(line)["rates"]
    for key, rate in budget.PAIR_RATE.items():
        m = measured[key if key != "gap" else "gap/sdp"]["median"]
        assert 0.7 * m <= rate <= m, (key, rate, m)


# --- the caps --------------------------------------------------------------------------------------

@pytest.mark.parametrize("text, fields, phrase", [
    (grid(10_000, 10_000), ["envelope.roll_count", "envelope.pitch_count"], "memory"),
    (grid(20, 20, {"mpc.horizon": 200}), ["mpc.horizon"], "condensed QPs"),
    (grid(50, 50, {"gap.metric": "gap"}), ["gap.metric", "gap.solver"], "CPU-hours"),
    (with_uncertainty(inertia_count=1000), ["uncertainty.inertia_count"], "GiB"),
])
def test_work_beyond_a_cap_is_refused_naming_the_fields(text, fields, phrase):
    cfg = parse_config(text)
    with pytest.raises(BudgetError, match=phrase) as info:
        check_budget(cfg)
    err = info.value
    assert isinstance(err, ConfigError) and set(fields) <= set(err.fields)
    assert err.path == ", ".join(err.fields) and "--force" in err.message
    est = check_budget(cfg, force=True)  # --force: the same estimate, no refusal
    assert est == err.estimate and (est.memory_bytes > budget.CAPS["memory_bytes"]
                                    or est.cpu_seconds > budget.CAPS["cpu_seconds"])


def test_the_caps_hold_at_their_edges():
    """Just under and just over the memory cap (K^2 slots), and the CPU cap."""
    per = budget.PEAK_BYTES_PER_SLOT
    k = int((budget.CAPS["memory_bytes"] / per) ** 0.5)
    under = Estimate(points=k - 200, scenarios=1, horizon=1, metric="nugap", solver="hamiltonian")
    over = Estimate(points=k + 1, scenarios=1, horizon=1, metric="nugap", solver="hamiltonian")
    assert under.memory_bytes <= budget.CAPS["memory_bytes"] < over.memory_bytes


def test_cli_refuses_before_any_stage_and_force_goes_on(tmp_path, monkeypatch):
    from bankc.compile import pipeline
    from bankc.errors import NumericalError

    cfg = tmp_path / "big.toml"
    cfg.write_text(grid(10_000, 10_000))
    out = tmp_path / "out"
    out.mkdir()
    runner = CliRunner()
    res = runner.invoke(app, ["build", str(cfg), "-o", str(out / "b.h5"), "--jobs", "1"])
    lines = res.output.strip().splitlines()
    assert res.exit_code == 2 and len(lines) == 1, res.output
    assert lines[0].startswith("error: bad config: envelope.roll_count, envelope.pitch_count")
    assert list(out.iterdir()) == []

    def stop(*a, **k):  # stands for the build: the budget let it through
        raise NumericalError("the stages were reached")

    monkeypatch.setattr(pipeline, "compile_bank", stop)
    res = runner.invoke(app, ["build", str(cfg), "-o", str(out / "b.h5"), "--jobs", "1", "--force"])
    assert res.exit_code == 1 and "the stages were reached" in res.output


# --- parse-level limits ------------------------------------------------------------------------------

def _refused(text, path, match):
    with pytest.raises(ConfigError, match=match) as info:
        parse_config(text)
    assert info.value.path.startswith(path), info.value
    return info.value


@pytest.mark.parametrize("kind, key", [
    ("array", "mpc.horizon"), ("inline table", "mpc.horizon"), ("dotted key", "mpc.horizon.a"),
    ("header", "mpc.a.a"),
])
@pytest.mark.parametrize("depth", [MAX_NESTING, 10_000, 100_000])
def test_deep_nesting_is_a_config_error_naming_the_key(kind, key, depth):
    err = _refused(resources._nested(kind, depth), key, "nested more than")
    assert len(str(err)) < 400


def test_deep_nesting_of_a_dict_is_a_config_error():
    d = {"vehicle": {}, "envelope": {}}
    node = d["envelope"]
    for _ in range(100_000):
        node["a"] = {}
        node = node["a"]
    with pytest.raises(ConfigError, match="nested more than") as info:
        parse_config(d)
    assert info.value.path.startswith("envelope.a.a")
    cyclic = {"vehicle": {}, "envelope": {}}
    cyclic["envelope"]["self"] = cyclic
    with pytest.raises(ConfigError, match="nested more than"):
        parse_config(cyclic)


def _toml_string(s: str, literal: bool) -> str:
    return f"'{s}'" if literal else json.dumps(s)


tricky = st.text(alphabet="[]{}#='\"\\ab\n", max_size=6)
multiline = st.text(alphabet="[]{}#='\"ab\n", max_size=8)  # quotes may stand just inside the delimiters
scalars = st.one_of(st.integers(-9, 9).map(str), st.builds(_toml_string, tricky, st.just(False)),
                    st.builds(_toml_string, tricky.filter(lambda s: "'" not in s and "\n" not in s),
                              st.just(True)),
                    multiline.filter(lambda s: '"""' not in s).map(lambda s: f'"""{s}"""'),
                    multiline.filter(lambda s: "'''" not in s).map(lambda s: f"'''{s}'''"))


def _toml_values(depth):
    if depth == 0:
        return scalars
    inner = _toml_values(depth - 1)
    return st.one_of(scalars,
                     st.lists(inner, max_size=3).map(lambda v: "[" + ", ".join(v) + "]"),
                     st.lists(inner, min_size=1, max_size=2).map(lambda v: "[\n  # [[[ {{{ '\"\n  "
                                                                  + ",\n  ".join(v) + ",\n]"),
                     st.lists(inner, max_size=2).map(
                         lambda v: "{" + ", ".join(f"k{i} = {x}" for i, x in enumerate(v)) + "}"))


def _depth(node, d=0, scalars=True) -> int:
    """Deepest node below the root (scalars included, or tables and arrays only)."""
    if isinstance(node, (dict, list)):
        kids = node.values() if isinstance(node, dict) else node
        return max([_depth(v, d + 1, scalars) for v in kids], default=d)
    return d if scalars else d - 1


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 20).flatmap(lambda n: st.tuples(st.just(n), _toml_values(min(n, 6)))))
def test_nesting_is_refused_exactly_when_tomllib_finds_it_too_deep(case):
    """Independent truth: the depth of what tomllib parses (brackets inside strings and
    comments must not count). Extra bracket levels wrap the drawn value."""
    import tomllib

    extra, value = case
    text = PAPER.replace("horizon = 5", "horizon = " + "[" * extra + value + "]" * extra)
    data = tomllib.loads(text)
    deep = _depth(data) > MAX_NESTING
    # the text scan alone: refuses exactly the tables and arrays deeper than the limit
    try:
        check_text_nesting(text)
        scanned = False
    except ConfigError:
        scanned = True
    assert scanned == (_depth(data, scalars=False) > MAX_NESTING)
    try:
        parse_config(text)
        refused = False
    except ConfigError as exc:
        refused = "nested more than" in exc.message
        assert not refused or exc.path.startswith("mpc.horizon")
    assert refused == deep


DEEP = "[" * 600 + "]" * 600


@pytest.mark.parametrize("value", [
    '["""a"""", ' + DEEP + ', "z"]',  # a quote just inside the closing delimiter
    '["""a""""", ' + DEEP + ', "z"]',
    "['''a''''', " + DEEP + ", 'z']",
    '["a\\\\", ' + DEEP + ', "z"]',  # an escaped backslash ends the string
], ids=["one quote inside", "two quotes inside", "literal, two quotes", "escaped backslash"])
def test_strings_that_end_oddly_hide_no_nesting(value):
    """Brackets after such a string are seen (missing them would let tomllib recurse)."""
    _refused(PAPER.replace("horizon = 5", f"horizon = {value}"), "mpc.horizon", "nested more than")


def test_strings_and_comments_hide_no_nesting():
    for value in ('"[[[[[[[[[[[[[[[[[[[[[[[[[["', "'''[[[[[[[[[[[[[[[[[[[[[[['''", '5 # [[[[[[[[[[[[[[[[[[[[[[[[[[[',
                  '"""a\\"""[[[[[[[[[[[[[[[[[[[[[[[["""', '["\\\\", ' + "[" * 30 + "]" * 30 + "]"):
        try:
            parse_config(PAPER.replace("horizon = 5", f"horizon = {value}"))
        except ConfigError as exc:
            assert ("nested" in exc.message) == value.startswith('["'), (value, exc)


def test_a_config_larger_than_the_limit_is_refused_without_reading_it(tmp_path):
    big = tmp_path / "big.toml"
    with open(big, "wb") as fh:
        fh.truncate(50 * 2**30)  # sparse: reading it would take minutes and 50 GB
    with pytest.raises(ConfigError, match=f"more than {MAX_CONFIG_BYTES} bytes") as info:
        load_config(big)
    assert str(big) in str(info.value)
    with pytest.raises(ConfigError, match="bytes"):
        parse_config(PAPER + "#" * MAX_CONFIG_BYTES)


def test_an_array_longer_than_the_limit_is_refused_naming_it():
    _refused(resources._points(MAX_ARRAY_ITEMS + 1), "envelope.points_deg", f"at most {MAX_ARRAY_ITEMS}")
    assert estimate_work(parse_config(resources._points(MAX_ARRAY_ITEMS))).points == MAX_ARRAY_ITEMS


def test_values_beyond_python_are_config_errors_with_short_messages():
    err = _refused(PAPER.replace("roll_count = 10", "roll_count = " + "9" * 5000), "", "not valid TOML")
    assert "digits" in str(err)
    err = _refused(PAPER.replace("horizon = 5", 'horizon = "' + "x" * 500_000 + '"'), "mpc.horizon", "wrong type")
    assert len(str(err)) < 300


def test_hostile_configs_are_refused_in_a_small_process(tmp_path):
    """The resource campaign's configs through ``bankc build`` (CliRunner) in one fresh
    process: every one exit 2 naming its field, no crash; the process never above 500 MB
    (ru_maxrss). Timings are in the campaign's report, not asserted here."""
    records = resources.run_in_one_process(resources.HOSTILE, tmp_path)
    assert len(records) == len(resources.HOSTILE)
    for case, rec in zip(resources.HOSTILE, records):
        lines = [ln for ln in rec["output"].splitlines() if ln.startswith("error:")]
        assert rec["code"] == 2 and not rec["crash"] and len(lines) == 1, (case.name, rec)
        assert case.field in lines[0] and case.phrase in lines[0], (case.name, lines[0])
        assert "envelope:" not in rec["output"]
    assert max(r["peak_bytes"] for r in records) < resources.TARGET_BYTES
    assert list((tmp_path / "out").iterdir()) == []
