"""``bankc inspect --validate``: the file's manifest against the JSON Schema, then the reader, then the review."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

from bankc import format as fmt
from bankc import format_schema
from bankc.errors import BankError
from bankc.review.checks import LAYOUT_RANK, Problem, review
from bankc.review.margins import margin_warnings
from bankc.review.view import BankView, open_bank
from bankc.runtime.read import foreign_format

__all__ = ["Validation", "validate", "schema_path"]


@dataclass(frozen=True)
class Validation:
    """Outcome of :func:`validate`.

    Attributes
    ----------
    file : str
    schema : str
        The schema file checked against, or ``"<built-in>"``.
    problems : list of Problem
        Empty when valid; the first names the first bad element.
    warnings : list of str
    view : BankView or None
        The bank, when it loaded.
    """

    file: str
    schema: str
    problems: list = field(default_factory=list)
    warnings: list = field(default_factory=list)
    view: BankView | None = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return not self.problems

    def to_dict(self) -> dict:
        """JSON form: ``ok``, ``file``, ``schema``, ``key`` and ``message`` of the first
        problem (None when valid), ``problems`` and ``warnings``."""
        first = self.problems[0] if self.problems else None
        return {"ok": self.ok, "file": self.file, "schema": self.schema,
                "key": first.key if first else None, "message": first.message if first else None,
                "problems": [[p.key, p.message] for p in self.problems], "warnings": list(self.warnings)}


def schema_path() -> Path | None:
    """``schemas/bank.schema.json`` of the source tree bankc runs from, or None if absent."""
    p = Path(__file__).resolve().parents[2] / "schemas" / "bank.schema.json"
    return p if p.is_file() else None


_FIELD_RANK = {"missing": 0, "kind": 1, "dtype": 2, "shape": 3, "units": 4, "fletcher32": 5, "chunked": 6}


def _schema_message(key, field, value, entry, error) -> str:
    """Expected vs actual for one failing manifest element, in the reader's words where it has them."""
    it = fmt.BY_PATH.get(key)
    if field == "truncated":
        return "the file has too many objects or too deep groups to describe"
    if field == "missing":
        return "required element missing" if key is not None and key.startswith("/") else \
            f"{error.message}"
    if key == f"/@{fmt.ATTR_FORMAT}" and field == "value":
        return foreign_format(value)
    if field == "value":
        return f"root attribute value {value!r}: {error.message}"
    if field == "kind":
        return f"expected a {error.validator_value}, found a {entry.get('kind')}"
    if it is not None and field == "dtype":
        return f"expected kind {it.kind}, found dtype {entry.get('dtype')}"
    if it is not None and field == "shape":
        got = entry.get("shape")
        return f"wrong shape; expected {it.shape} instead of {None if got is None else tuple(got)}"
    if it is not None and field == "units":
        if "units" not in entry:
            return f"units attribute missing, expected {it.units!r}"
        return f"units {entry['units']!r}, expected {it.units!r}"
    if field == "fletcher32":
        return "numeric array without the fletcher32 checksum"
    if field == "chunked":
        return "numeric array not chunked (fletcher32 needs chunks)"
    return error.message


def _schema_problems(schema: dict, manifest: dict) -> list:
    """Problems of a manifest against the schema, one per HDF5 path, in layout order."""
    import jsonschema

    found = []
    for error in jsonschema.Draft202012Validator(schema).iter_errors(manifest):
        loc = list(error.absolute_path)
        if error.validator == "required" and isinstance(error.instance, dict):
            locs = [(loc + [name], True) for name in error.validator_value if name not in error.instance]
        else:
            locs = [(loc, False)]
        for where, missing in locs:
            key, field, value, entry = _locate(where, missing, manifest)
            group = 0 if key is not None and key.startswith("/@") else 1 if key is not None else 2
            rank = (group, LAYOUT_RANK.get(key, len(LAYOUT_RANK)), key or "", _FIELD_RANK.get(field, 9))
            found.append((rank, key, _schema_message(key, field, value, entry, error)))
    problems, keys = [], set()
    for _, key, message in sorted(found, key=lambda f: f[0]):
        if key not in keys:
            keys.add(key)
            problems.append(Problem(key, f"schema: {message}"))
    return problems


def _locate(where: list, missing: bool, manifest: dict) -> tuple:
    """(HDF5 key, failing field, root attribute value, manifest entry) of one schema error.

    ``where`` is the error's path into the manifest; ``missing`` says a required name
    is absent there. The key is None when the error is about the manifest as a whole.
    """
    key = field = value = None
    entry = {}
    if where[:1] == ["paths"] and len(where) > 1:
        key = str(where[1])
        entry = manifest["paths"].get(key, {}) if isinstance(manifest.get("paths"), dict) else {}
        entry = entry if isinstance(entry, dict) else {}
        field = "missing" if missing and len(where) == 2 else (str(where[2]) if len(where) > 2 else None)
    elif where[:1] == ["root_attributes"] and len(where) > 1:
        key = f"/@{where[1]}"
        field = "missing" if missing and len(where) == 2 else "value"
        value = manifest["root_attributes"].get(where[1])
    elif where[:1] == ["truncated"]:
        field = "truncated"
    if key is not None and key.startswith("/@") and field == "missing":
        field, value = ("value", None) if key == f"/@{fmt.ATTR_FORMAT}" else ("missing", None)
    return key, field, value, entry


def validate(path, schema=None, trust=None) -> Validation:
    """Check a bank against the schema, its checksums, its digest and itself.

    In order: the :func:`bankc.format_schema.manifest` of the file (its structure, no data) must
    validate against the JSON Schema file (``jsonschema``, draft 2020-12): required paths,
    dtype kinds, shapes, ``units``, fletcher32 and the root attributes; the first problem
    names the HDF5 path of the first failing element. Then
    :func:`bankc.runtime.read.load_bank` checks the file as the runtime does (hostile
    structure, dimensions consistent across arrays, fletcher32 checksums, content digest,
    meaning of the runtime data) and :func:`review` checks the review data. A valid bank whose
    served loops' worst margin (:func:`bankc.review.margins.margins`) is below a floor of
    :data:`bankc.compile.margins.FLOORS` gets a warning.

    Parameters
    ----------
    path : str or os.PathLike
        The bank.
    schema : str or os.PathLike, optional
        Schema file (default :func:`schema_path`, else the built-in
        :func:`bankc.format_schema.json_schema`).
    trust : optional
        Trusted public keys, as :func:`bankc.runtime.read.load_bank`'s ``trust``.

    Returns
    -------
    Validation
        Never raises for a bad bank: the first problem names the HDF5 key.
    """
    file = os.fspath(path)
    label, doc, unusable = _read_schema(schema if schema is not None else schema_path())
    if unusable is not None:
        return Validation(file, label, [unusable])
    try:
        manifest = format_schema.manifest(file) if os.path.isfile(file) else None
    except (OSError, KeyError, ValueError, RuntimeError, TypeError):
        manifest = None  # not a readable HDF5 file: load_bank names the reason below
    if manifest is not None and manifest["root_attributes"].get(fmt.ATTR_FORMAT) != fmt.FORMAT_NAME:
        manifest = None  # not a bankc bank: one problem, load_bank's, not one per schema rule
    if manifest is not None:
        problems = _schema_problems(doc, manifest)
        if problems:
            return Validation(file, label, problems)
    try:
        view = open_bank(file, trust)
    except BankError as exc:
        return Validation(file, label, [Problem(exc.key, exc.message)])
    problems, notes = review(view)
    if not problems:  # the floors of the served loops' margins (a warning, never a problem)
        notes += margin_warnings(view)
    return Validation(file, label, problems, notes, view)


def _read_schema(schema) -> tuple[str, dict | None, Problem | None]:
    """(label, schema document, why it cannot be used): the built-in schema when ``schema`` is None."""
    import jsonschema

    if schema is None:
        return "<built-in>", format_schema.json_schema(), None
    label = os.fspath(schema)
    try:
        doc = json.loads(Path(schema).read_text("utf-8"))
        jsonschema.Draft202012Validator.check_schema(doc)
    except (OSError, ValueError) as exc:
        return label, None, Problem(None, f"schema {label} unreadable: {exc}")
    except jsonschema.SchemaError as exc:
        return label, None, Problem(None, f"schema {label} is not a JSON Schema: {exc.message}; "
                                    "regenerate it with: python -m bankc.format_schema > schemas/bank.schema.json")
    return label, doc, None
