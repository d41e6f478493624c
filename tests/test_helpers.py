"""The shared test helpers themselves: ``helpers.configs`` writes every committed config back
to the same data, and refuses what TOML (or its subset) cannot hold."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest

from helpers.configs import (
    DELETE,
    EXAMPLES,
    default_config,
    dump_toml,
    load_example,
    with_overrides,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
COMMITTED = sorted(EXAMPLES.glob("*.toml")) + [ROOT / "bankc" / "data" / "paper.toml"]


def _same(a, b) -> bool:
    """Equal values of equal types all the way down (1 == 1.0 == True would not do); NaN
    equals NaN, and -0.0 is not 0.0."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    return a == b


@pytest.mark.parametrize("path", COMMITTED, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_committed_config_round_trips(path):
    data = tomllib.loads(path.read_text("utf-8"))
    assert data  # not an empty file
    assert _same(tomllib.loads(dump_toml(data)), data)


def test_the_loaders_read_the_committed_files():
    assert _same(default_config(), tomllib.loads((ROOT / "bankc/data/paper.toml").read_text()))
    assert _same(load_example("flight"), tomllib.loads((EXAMPLES / "flight.toml").read_text()))
    assert load_example("flight")["reduction"]["pinned_deg"] == [[0.0, 0.0]]


def test_values_round_trip_exactly():
    data = {
        "top": 1,
        "a": {
            "floats": [0.1, 1 / 3, -0.0, 1e-300, 5e-324, 1.7976931348623157e308, 1e16, 1.22e-5,
                       math.inf, -math.inf],
            "nan": math.nan,
            "ints": [0, -7, 2**63 - 1],
            "bools": [True, False],
            "nested": [[0.0, 1.5], [-2.0, 3]],
            "empty": [],
            "text": 'quote " backslash \\ newline \n tab \t del \x7f nul \x00 e\u0301 \U0001F681',
            "dotted.key": "needs quotes",
            "b": {"deep": {"x": 1}},
        },
        "empty": {},
        "only_tables": {"c": {"y": "z"}},
    }
    assert _same(tomllib.loads(dump_toml(data)), data)


@pytest.mark.parametrize("value", [None, (1, 2), {1, 2}, 1j, b"bytes", [{"a": None}], [None], object()],
                         ids=["None", "tuple", "set", "complex", "bytes", "inline table of None",
                              "list of None", "object"])
def test_an_unsupported_type_is_a_type_error(value):
    with pytest.raises(TypeError):
        dump_toml({"t": {"k": value}})
    with pytest.raises(TypeError):
        dump_toml({"t": {1: "non-string key"}})


def test_a_list_of_inline_tables_round_trips():
    """vehicle.rotors: a list of tables, written as inline tables and read back alike."""
    cfg = {"vehicle": {"rotors": [{"px": 0.2, "py": -0.1, "km": 0.016}, {"px": -0.2, "py": 0.1, "km": -0.016}]}}
    assert tomllib.loads(dump_toml(cfg)) == cfg


def test_numpy_floats_are_written_as_floats():
    np = pytest.importorskip("numpy")
    assert tomllib.loads(dump_toml({"t": {"x": np.float64(0.1)}})) == {"t": {"x": 0.1}}
    with pytest.raises(TypeError):  # not an int subclass: refused, not written as its repr
        dump_toml({"t": {"x": np.int64(3)}})


def test_overrides_copy_set_add_and_delete():
    base = default_config()
    cfg = with_overrides(base, {"envelope.roll_count": 4, "gap.solver": "hamiltonian",
                                "uncertainty.mass_count": 2, "vehicle.mass": DELETE})
    assert cfg["envelope"]["roll_count"] == 4 and cfg["gap"]["solver"] == "hamiltonian"
    assert cfg["uncertainty"] == {"mass_count": 2} and "mass" not in cfg["vehicle"]
    assert _same(base, default_config())  # the input is untouched
    pts = [[0.0, 0.0]]
    listed = with_overrides(base, {"envelope.points_deg": pts})
    pts.append([1.0, 1.0])  # the value is copied too
    assert listed["envelope"]["points_deg"] == [[0.0, 0.0]]
    with pytest.raises(KeyError):
        with_overrides(base, {"vehicle.wings": DELETE})
    with pytest.raises(TypeError):
        with_overrides(base, {"vehicle.mass.kg": 1.0})
