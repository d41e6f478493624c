"""A bank file's structure as JSON (:func:`manifest`) and the JSON Schema it must satisfy
(:func:`json_schema`, written to ``schemas/bank.schema.json`` by ``python -m bankc.format_schema``).

Both derive from :data:`bankc.format.LAYOUT`; ``bankc inspect --validate``
(:mod:`bankc.review.schema`) checks the one against the other. This module imports
:mod:`bankc.format`, never the other way round.
"""

from __future__ import annotations

import json

import numpy as np

from bankc.format import (
    ATTR_DIGEST,
    ATTR_DIGEST_ALGO,
    ATTR_DIGEST_ITEMS,
    ATTR_FORMAT,
    ATTR_VERSION,
    DIGEST_ALGO,
    FORMAT_NAME,
    FORMAT_VERSION,
    LAYOUT,
    SUPPORTED_MAJOR,
    Item,
    split_path,
)

__all__ = ["manifest", "json_schema", "SYMBOLS", "DTYPE_KINDS", "MANIFEST_MAX_ENTRIES",
           "MANIFEST_MAX_DEPTH"]


#: Symbolic dimensions of :data:`LAYOUT`: the smallest value of each.
SYMBOLS = {"M": 1, "K": 1, "S": 1, "Mr": 1, "N": 1, "NB": 1, "n_roll": 0, "n_pitch": 0, "ni": 0, "nc": 0,
           "n_pivots": 1, "n_rotors": 4}

#: Layout kind -> the manifest dtype kinds a reader accepts for it (integers widen to f8).
DTYPE_KINDS = {"f8": ["float", "int", "uint"], "i8": ["int", "uint"], "str": ["string"], "bool": ["bool"]}

#: Bounds of :func:`manifest` on a hostile file: entries (objects + attributes) and group depth.
MANIFEST_MAX_ENTRIES = 65536
MANIFEST_MAX_DEPTH = 32

_ROOT_VALUE_BYTES = 2**20  # root attribute values larger than this are described, not read


def _dtype_kind(dtype, h5py) -> str:
    """The manifest's name for the kind of an HDF5 dtype."""
    if h5py.check_string_dtype(dtype) is not None:
        return "string"
    if h5py.check_ref_dtype(dtype) is not None:
        return "reference"
    if h5py.check_vlen_dtype(dtype) is not None:
        return "vlen"
    if dtype.kind != "b" and h5py.check_enum_dtype(dtype) is not None:
        return "enum"
    if dtype.names is not None:
        return "compound"
    return {"b": "bool", "i": "int", "u": "uint", "f": "float", "c": "complex"}.get(dtype.kind, "other")


def _shape(shape):
    return None if shape is None else [int(d) for d in shape]


def _small_text(attrs, name, aid, h5py):
    """The value of a string attribute (scalar or 1-D), or None if it is not one or too large."""
    if h5py.check_string_dtype(aid.dtype) is None or len(aid.shape or ()) > 1 or aid.shape is None:
        return None
    n = int(np.prod(aid.shape)) if aid.shape else 1
    if n * max(aid.dtype.itemsize, 1) > _ROOT_VALUE_BYTES:
        return None
    value = attrs[name]
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if isinstance(value, str):
        return value
    return [x.decode("utf-8", "replace") if isinstance(x, bytes) else str(x) for x in np.ravel(value)]


def _root_value(attrs, name, aid, h5py):
    text = _small_text(attrs, name, aid, h5py)
    if text is not None:
        return text
    if aid.shape == () and aid.dtype.kind in "biuf" and h5py.check_enum_dtype(aid.dtype) is None:
        v = np.asarray(attrs[name]).item()
        return None if isinstance(v, float) and not np.isfinite(v) else v
    return None


def manifest(h5file_or_path) -> dict:
    """Describe an HDF5 file's structure as JSON-ready data (validated by ``bank.schema.json``).

    A pure metadata walk: no dataset is read, links are recorded and never followed,
    a group reached twice by hard links is described once, and the walk stops at
    :data:`MANIFEST_MAX_ENTRIES` entries or :data:`MANIFEST_MAX_DEPTH` levels (setting
    ``truncated``). Only the ``units`` attribute of datasets and the root attributes
    are read, and only when they are strings (or numeric scalars, on the root).

    Parameters
    ----------
    h5file_or_path : h5py.File or h5py.Group or str or os.PathLike
        An open file (left open) or a path (opened read-only, without locking).

    Returns
    -------
    dict
        ``{"root_attributes": {name: value}, "paths": {hdf5_path: entry}, "truncated": bool}``.
        An entry has ``kind`` (``"group"``, ``"dataset"``, ``"attribute"``, ``"soft_link"``,
        ``"external_link"``, ``"user_link"``, ``"datatype"``, ``"unreadable"``); datasets and
        attributes add ``dtype`` (``"float"``, ``"int"``, ``"uint"``, ``"bool"``, ``"string"``,
        ...) and ``shape`` (list of int, None for a null dataspace); datasets add
        ``chunked``, ``fletcher32``, ``virtual``, ``external`` and, when present, ``units``
        (None if not a string). Paths: ``/g/d`` for objects, ``/g/d@a`` (``/@a`` on the root)
        for attributes.

    Raises
    ------
    OSError
        The path is not a readable HDF5 file.
    """
    import os

    import h5py

    if isinstance(h5file_or_path, h5py.Group):
        return _manifest(h5file_or_path, h5py)
    with h5py.File(os.fspath(h5file_or_path), "r", locking=False) as f:
        return _manifest(f, h5py)


def _manifest(root, h5py) -> dict:
    paths: dict = {"/": {"kind": "group"}}
    out = {"root_attributes": {}, "paths": paths, "truncated": False}
    seen = {root.id}
    _attributes("/", root, out, h5py)
    stack = [("/", root, 0)]
    while stack:
        path, grp, depth = stack.pop()
        for name in grp:
            if len(paths) >= MANIFEST_MAX_ENTRIES:
                out["truncated"] = True
                return out
            key = f"{path.rstrip('/')}/{name}"
            try:
                entry = _link_entry(grp.get(name, getlink=True), h5py)
                if entry is not None:  # not followed
                    paths[key] = entry
                    continue
                obj = grp[name]
                paths[key] = _object_entry(obj, h5py)
                if isinstance(obj, h5py.Group):
                    if obj.id in seen:
                        paths[key]["seen_before"] = True
                        continue
                    seen.add(obj.id)
                    if depth + 1 >= MANIFEST_MAX_DEPTH:
                        out["truncated"] = True
                    else:
                        stack.append((key, obj, depth + 1))
                _attributes(key, obj, out, h5py)
            except (OSError, KeyError, ValueError, RuntimeError, TypeError):
                paths[key] = {"kind": "unreadable"}
    return out


def _link_entry(link, h5py) -> dict | None:
    """The entry of a soft, external or user-defined link; None for a hard link (followed)."""
    if isinstance(link, h5py.SoftLink):
        return {"kind": "soft_link", "target": str(link.path)}
    if isinstance(link, h5py.ExternalLink):
        return {"kind": "external_link", "target": f"{link.filename}:{link.path}"}
    if not isinstance(link, h5py.HardLink):
        return {"kind": "user_link"}
    return None


def _object_entry(obj, h5py) -> dict:
    """The entry of a dataset, a group or a named datatype."""
    if isinstance(obj, h5py.Dataset):
        entry = {"kind": "dataset", "dtype": _dtype_kind(obj.dtype, h5py), "shape": _shape(obj.shape),
                 "chunked": obj.chunks is not None, "fletcher32": bool(obj.fletcher32),
                 "virtual": bool(obj.is_virtual), "external": bool(obj.external)}
        if "units" in obj.attrs:
            entry["units"] = _small_text(obj.attrs, "units", obj.attrs.get_id("units"), h5py)
            if isinstance(entry["units"], list):
                entry["units"] = None
        return entry
    if isinstance(obj, h5py.Group):
        return {"kind": "group"}
    return {"kind": "datatype"}


def _attributes(path: str, obj, out: dict, h5py) -> None:
    """Record the attributes of ``obj`` (at ``path``) in ``out``; the root's values too."""
    paths = out["paths"]
    for name in obj.attrs:
        if len(paths) >= MANIFEST_MAX_ENTRIES:
            out["truncated"] = True
            return
        key = f"/@{name}" if path == "/" else f"{path}@{name}"
        try:
            aid = obj.attrs.get_id(name)
            paths[key] = {"kind": "attribute", "dtype": _dtype_kind(aid.dtype, h5py),
                          "shape": _shape(aid.shape)}
            if path == "/":
                out["root_attributes"][name] = _root_value(obj.attrs, name, aid, h5py)
        except (OSError, KeyError, ValueError, RuntimeError, TypeError):
            paths[key] = {"kind": "unreadable"}


def _dim_schema(sym) -> dict:
    if isinstance(sym, int):
        return {"const": sym}
    name = sym.lstrip("0123456789")
    coef = int(sym[:len(sym) - len(name)] or 1)
    d = {"description": sym, "type": "integer", "minimum": coef * SYMBOLS[name]}
    if coef > 1:
        d["multipleOf"] = coef
    return d


def _shape_schema(dims: list) -> dict:
    if not dims:
        return {"type": "array", "maxItems": 0}
    return {"type": "array", "prefixItems": dims, "minItems": len(dims), "items": False}


def _item_schema(it: Item) -> dict:
    props = {"kind": {"const": "attribute" if it.is_attr else "dataset"},
             "dtype": {"enum": DTYPE_KINDS[it.kind]},
             "shape": _shape_schema([_dim_schema(d) for d in it.shape])}
    out = {"description": it.doc, "type": "object", "required": ["kind", "dtype", "shape"],
           "properties": props}
    if it.is_attr:
        return out
    props["units"] = {"const": it.units}
    out["required"].append("units")
    if it.kind != "str" and it.shape:
        checked = {"properties": {"fletcher32": {"const": True}, "chunked": {"const": True}},
                   "required": ["fletcher32", "chunked"]}
        if all(isinstance(d, int) or SYMBOLS[d.lstrip("0123456789")] > 0 for d in it.shape):
            out["allOf"] = [checked]
        else:  # may be empty: checksummed only when it has elements
            out["allOf"] = [{"if": {"properties": {"shape": {"contains": {"const": 0}}}}, "else": checked}]
    return out


#: Root attributes and their schemas (values in the manifest's ``root_attributes``).
_ROOT_SCHEMA = {
    ATTR_FORMAT: {"const": FORMAT_NAME},
    ATTR_VERSION: {"type": "string", "pattern": "^" + SUPPORTED_MAJOR.__str__() + r"\.[0-9]+$"},
    ATTR_DIGEST: {"type": "string", "pattern": "^[0-9a-f]{64}$"},
    ATTR_DIGEST_ALGO: {"const": DIGEST_ALGO},
    ATTR_DIGEST_ITEMS: {"type": "array", "items": {"type": "string", "pattern": "^/"}, "uniqueItems": True},
}


def json_schema() -> dict:
    """JSON Schema (2020-12) of a bank's :func:`manifest` (written to ``schemas/bank.schema.json``).

    It encodes the required paths, their dtype kinds, fixed dimensions exactly and
    symbolic ones as bounded integers, ``units``, fletcher32 + chunking of non-empty
    numeric arrays and the root attributes. Unknown paths are allowed (a newer minor
    version may add elements); consistency across dimensions is the reader's check.
    """
    paths = {}
    for name in _ROOT_SCHEMA:
        shape = [{"type": "integer", "minimum": 0}] if name == ATTR_DIGEST_ITEMS else []
        paths[f"/@{name}"] = {"type": "object", "required": ["kind", "dtype", "shape"], "properties": {
            "kind": {"const": "attribute"}, "dtype": {"enum": ["string"]},
            "shape": _shape_schema(shape)}}
    groups = set()
    for it in LAYOUT:  # the groups holding layout datasets and attributes
        parts = split_path(it.path)[0].strip("/").split("/")
        groups.update("/" + "/".join(parts[:k]) for k in range(1, len(parts) + it.is_attr))
    groups = sorted(groups - {"/"})
    for g in groups:
        paths[g] = {"type": "object", "required": ["kind"], "properties": {"kind": {"const": "group"}}}
    for it in LAYOUT:
        paths[it.path] = _item_schema(it)
    required = [f"/@{n}" for n in _ROOT_SCHEMA] + [it.path for it in LAYOUT if it.required]
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"https://bankc.invalid/schemas/bank/{FORMAT_VERSION}/bank.schema.json",
        "title": f"bankc bank manifest, format {FORMAT_NAME} {FORMAT_VERSION}",
        "description": "Validates bankc.format_schema.manifest(file): the structure of an HDF5 bank (no data). "
                       "Keys of 'paths' are HDF5 paths: '/g/d' an object, '/g@a' an attribute.",
        "type": "object",
        "required": ["root_attributes", "paths"],
        "properties": {
            "truncated": {"const": False},
            "root_attributes": {"type": "object", "required": list(_ROOT_SCHEMA), "properties": _ROOT_SCHEMA},
            "paths": {"type": "object", "required": required, "properties": paths,
                      "additionalProperties": {"$ref": "#/$defs/element"}},
        },
        "$defs": {"element": {"type": "object", "required": ["kind"], "properties": {"kind": {"enum": [
            "group", "dataset", "attribute", "soft_link", "external_link", "user_link", "datatype",
            "unreadable"]}}}},
    }


if __name__ == "__main__":  # pragma: no cover
    print(json.dumps(json_schema(), indent=2))
