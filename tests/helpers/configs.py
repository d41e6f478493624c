"""Build configs as data, not by editing their text.

:func:`load_example` / :func:`default_config` read a committed config into a dict,
:func:`with_overrides` changes dotted keys of a copy, :func:`dump_toml` writes it back as TOML
(for ``bankc build`` and for tests that pass TOML text). The writer is the tests' own, not
``bankc.compile.config_toml``, and covers what bankc configs hold: tables (nested ones as
``[a.b]``), strings, booleans, integers, floats and arrays of these (arrays of arrays too, as
``points_deg``); anything else is a TypeError. Floats are written with ``repr``, so they read
back as the same value.

Tests of malformed configs (syntax errors, deep nesting, hostile text) keep writing text.
"""

from __future__ import annotations

import copy
import re
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"

#: an override value that removes the key
DELETE = object()

__all__ = ["DELETE", "EXAMPLES", "default_config", "dump_toml", "load_example", "with_overrides"]


def load_example(name: str) -> dict:
    """``examples/NAME.toml`` as a dict."""
    return tomllib.loads((EXAMPLES / f"{name}.toml").read_text("utf-8"))


def default_config() -> dict:
    """The config embedded in bankc (``bankc/data/paper.toml``, what ``bankc build`` builds
    without a config) as a dict."""
    from bankc.compile.config import default_config_text

    return tomllib.loads(default_config_text())


def with_overrides(cfg: dict, overrides: dict) -> dict:
    """A deep copy of ``cfg`` with ``{"table.key": value}`` set (missing tables are made) or,
    for the value :data:`DELETE`, removed (KeyError if it is not there)."""
    out = copy.deepcopy(cfg)
    for dotted, value in overrides.items():
        *head, last = dotted.split(".")
        node = out
        for key in head:
            node = node.setdefault(key, {})
            if not isinstance(node, dict):
                raise TypeError(f"{dotted}: {key} is not a table")
        if value is DELETE:
            del node[last]
        else:
            node[last] = copy.deepcopy(value)
    return out


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_ESCAPES = {'"': '\\"', "\\": "\\\\", "\b": "\\b", "\t": "\\t", "\n": "\\n", "\f": "\\f", "\r": "\\r"}


def _key(k) -> str:
    if not isinstance(k, str):
        raise TypeError(f"cannot write a {type(k).__name__} key to TOML")
    return k if _BARE_KEY.fullmatch(k) else _string(k)


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in _ESCAPES:
            out.append(_ESCAPES[ch])
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(int(v))
    if isinstance(v, float):
        return repr(float(v))  # 'nan', 'inf', '-0.0', '1.22e-05' are TOML as they are; float():
        # a float subclass (numpy's) would repr as itself
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):  # an inline table (a rotor of vehicle.rotors)
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} to TOML: {v!r}")


def dump_toml(cfg: dict) -> str:
    """TOML text of ``cfg``: its plain keys first, then each table (``[a]``, ``[a.b]``) in
    order. ``tomllib.loads(dump_toml(cfg)) == cfg`` for what it writes."""
    lines: list[str] = []
    _table(cfg, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(table: dict, name: list[str], lines: list[str]) -> None:
    if not isinstance(table, dict):
        raise TypeError(f"cannot write {type(table).__name__} as a TOML table")
    plain = {k: v for k, v in table.items() if not isinstance(v, dict)}
    subtables = {k: v for k, v in table.items() if isinstance(v, dict)}
    if name and (plain or not subtables):  # a table of tables only needs no header of its own
        lines.extend(["", "[" + ".".join(_key(k) for k in name) + "]"])
    for k, v in plain.items():
        lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in subtables.items():
        _table(v, [*name, k], lines)
