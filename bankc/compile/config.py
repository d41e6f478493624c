"""Stage 1: the build config, from TOML text to a validated :class:`BuildConfig`.

The entry points (:func:`load_config`, :func:`parse_config`) of three rooms, each imported
from here:

* :mod:`bankc.compile.config_types`: the dataclasses, what a validated config *is*;
* :mod:`bankc.compile.config_parse`: the two passes that make one, the structure against
  ``schemas/build-config.schema.json`` (JSON Schema 2020-12, the ``jsonschema`` package,
  :func:`config_schema`), then the semantics, table by table, with the field checks of
  :mod:`bankc.compile.config_checks` (ranges, finiteness, matrix properties);
* :mod:`bankc.compile.parse_limits`: the bounds on the text before it is parsed.

Every failure is a :class:`bankc.errors.ConfigError` naming the dotted field path and the
allowed range. Defaults are filled in, so the text stored in a bank
(:meth:`BuildConfig.to_toml`, :mod:`bankc.compile.config_toml`) is complete.
"""

from __future__ import annotations

import sys
from importlib import resources

from bankc.compile.config_parse import build_config, check_schema, config_schema
from bankc.compile.config_types import (
    REDUCTION_METHODS,
    BuildConfig,
    EnvelopeConfig,
    GapConfig,
    MpcConfig,
    ReductionConfig,
    SwitchingConfig,
    UncertaintyConfig,
    VehicleConfig,
)
from bankc.compile.parse_limits import (
    MAX_CONFIG_BYTES,
    check_structure,
    check_text_nesting,
    check_text_size,
)
from bankc.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = [  # the dataclasses re-exported: every stage imports them from here
    "REDUCTION_METHODS", "VehicleConfig", "EnvelopeConfig", "GapConfig", "UncertaintyConfig", "MpcConfig",
    "ReductionConfig", "SwitchingConfig", "BuildConfig",
    "default_config_text", "load_config", "parse_config", "config_schema",
]


# ----------------------------------------------------------------------------- loading


def default_config_text() -> str:
    """The embedded default config: the paper's setup (``examples/paper.toml``)."""
    return resources.files("bankc.data").joinpath("paper.toml").read_text("utf-8")


def load_config(path=None) -> BuildConfig:
    """Read and validate a TOML config file (None: the embedded paper config).

    Raises
    ------
    ConfigError
        On unreadable files, TOML syntax errors, schema or semantic violations.
    """
    if path is None:
        return parse_config(default_config_text(), source="<embedded paper config>")
    try:
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError("", f"cannot read config file {path}: {exc.strerror}") from None
    check_text_size(raw, str(path))
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise ConfigError("", f"config file {path} is not UTF-8 text") from None
    return parse_config(text, source=str(path))


def parse_config(text: str | dict, *, source: str = "<string>") -> BuildConfig:
    """Validate config TOML text (or an already-parsed dict) into a :class:`BuildConfig`."""
    if isinstance(text, dict):
        data = text
    else:
        check_text_size(text.encode("utf-8", "surrogatepass"), source)
        check_text_nesting(text)
        try:
            data = tomllib.loads(text)
        except ValueError as exc:  # TOMLDecodeError, or an integer beyond Python's digit limit
            raise ConfigError("", f"{source} is not valid TOML: {exc}") from None
        except RecursionError:  # check_text_nesting should have seen it first
            raise ConfigError("", f"{source} nests arrays or tables too deep to parse") from None
    check_structure(data)
    check_schema(data)
    return build_config(data, source)
