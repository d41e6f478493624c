"""Seeded corruptions of a bank file: bytes (bit flips, overwrites, truncation, chunk swaps)
and HDF5 structure (deleted / retyped / swapped datasets, changed / deleted attributes).

Mutation ``i`` of seed ``s`` depends on ``(s, i)`` alone (``numpy.random.default_rng([s, i])``),
so any one of a campaign is reproduced by :func:`mutate` with the same arguments.
Byte offsets are drawn either uniformly over the file or over its *metadata*: every byte
that is not raw dataset storage (superblock, object headers, B-trees, heaps, free space),
where a flip reaches the parser rather than a checksummed chunk.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

#: Mutation kind -> weight in a campaign.
KINDS = {
    "bitflip": 16, "bitflip-meta": 18, "overwrite": 6, "overwrite-meta": 8, "zero-run-meta": 5,
    "truncate": 7, "append": 2, "chunk-swap": 4, "chunk-copy": 3,
    "delete-dataset": 5, "delete-attribute": 6, "change-attribute": 10, "swap-datasets": 4,
    "rewrite-value": 4, "retype-dataset": 2,
}


@dataclass
class Catalog:
    """What the mutations need to know about the original file.

    Attributes
    ----------
    data : bytes
        The file.
    raw : list of (path, offset, size)
        Raw storage of every dataset (one entry per chunk).
    meta : ndarray, shape (k, 2)
        [start, stop) byte ranges outside raw storage.
    datasets : list of str
        HDF5 paths of the datasets.
    attributes : list of (str, str)
        (object path, attribute name) of every attribute, the root's included.
    """

    data: bytes
    raw: list = field(default_factory=list)
    meta: np.ndarray = None
    datasets: list = field(default_factory=list)
    attributes: list = field(default_factory=list)

    @property
    def meta_size(self) -> int:
        return int((self.meta[:, 1] - self.meta[:, 0]).sum())


def catalog(path) -> Catalog:
    """Map the original bank: raw storage, metadata ranges, datasets, attributes."""
    import h5py

    cat = Catalog(data=Path(path).read_bytes())
    with h5py.File(path, "r") as f:
        cat.attributes += [("/", a) for a in f.attrs]

        def visit(name, obj):
            full = "/" + name
            cat.attributes.extend((full, a) for a in obj.attrs)
            if not isinstance(obj, h5py.Dataset):
                return
            cat.datasets.append(full)
            if obj.chunks is not None:
                for i in range(obj.id.get_num_chunks()):
                    info = obj.id.get_chunk_info(i)
                    cat.raw.append((full, int(info.byte_offset), int(info.size)))
            elif obj.id.get_offset() is not None:
                cat.raw.append((full, int(obj.id.get_offset()), int(obj.id.get_storage_size())))

        f.visititems(visit)
    edges, pos = [], 0
    for _, off, size in sorted(cat.raw, key=lambda r: r[1]):
        if off > pos:
            edges.append((pos, off))
        pos = max(pos, off + size)
    if pos < len(cat.data):
        edges.append((pos, len(cat.data)))
    cat.meta = np.array(edges, dtype=np.int64)
    return cat


def _offset(rng, cat: Catalog, meta: bool, span: int = 1) -> int:
    if not meta:
        return int(rng.integers(0, len(cat.data) - span + 1))
    k = int(rng.integers(0, cat.meta_size))
    for start, stop in cat.meta:
        if k < stop - start:
            return int(min(start + k, len(cat.data) - span))
        k -= stop - start
    raise AssertionError("offset outside the metadata ranges")


def _bytes_mutation(kind: str, rng, cat: Catalog, dst: Path) -> str:
    buf = bytearray(cat.data)
    meta = kind.endswith("-meta")
    if kind.startswith("bitflip"):
        spots = []
        for _ in range(int(rng.integers(1, 4))):
            off, bit = _offset(rng, cat, meta), int(rng.integers(0, 8))
            buf[off] ^= 1 << bit
            spots.append(f"{off}.{bit}")
        what = "bits " + " ".join(spots)
    elif kind.startswith("overwrite"):
        n = int(rng.integers(1, 17))
        off = _offset(rng, cat, meta, n)
        buf[off:off + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        what = f"{n} random bytes at {off}"
    elif kind == "zero-run-meta":
        n = int(rng.integers(1, 513))
        off = _offset(rng, cat, True, n)
        fill = 0xFF if rng.random() < 0.3 else 0x00
        buf[off:off + n] = bytes([fill]) * n
        what = f"{n} bytes of {fill:#04x} at {off}"
    elif kind == "truncate":
        n = int(rng.integers(0, len(buf)))
        del buf[n:]
        what = f"to {n} bytes"
    elif kind == "append":
        n = int(rng.integers(1, 4097))
        buf += rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        what = f"{n} random bytes appended"
    elif kind in ("chunk-swap", "chunk-copy"):
        by_size: dict = {}
        for entry in cat.raw:
            by_size.setdefault(entry[2], []).append(entry)
        pairs = [v for v in by_size.values() if len(v) > 1]
        group = pairs[int(rng.integers(0, len(pairs)))]
        a, b = (group[j] for j in rng.choice(len(group), 2, replace=False))
        (pa, oa, n), (pb, ob, _) = a, b
        chunk_a, chunk_b = bytes(buf[oa:oa + n]), bytes(buf[ob:ob + n])
        buf[ob:ob + n] = chunk_a
        if kind == "chunk-swap":
            buf[oa:oa + n] = chunk_b
        what = f"raw storage of {pa} {'swapped with' if kind == 'chunk-swap' else 'copied onto'} {pb}"
    else:
        raise ValueError(kind)
    dst.write_bytes(bytes(buf))
    return what


def _other_value(rng, value):
    """A replacement for an attribute or dataset value: near it, of another type, or absurd."""
    choices = ["empty-string", "long-string", "zero", "minus-one", "nan", "huge", "array", "bool",
               "string-array"]
    if isinstance(value, (str, bytes)):
        choices += ["edited-string"] * 4
    elif np.asarray(value).dtype.kind in "iuf":
        choices += ["next-float"] * 4
    pick = choices[int(rng.integers(0, len(choices)))]
    if pick == "edited-string":
        text = value.decode() if isinstance(value, bytes) else value
        if not text:
            return pick, "x"
        i = int(rng.integers(0, len(text)))
        return pick, text[:i] + chr((ord(text[i]) ^ (1 << int(rng.integers(0, 7)))) or 0x41) + text[i + 1:]
    if pick == "next-float":
        a = np.array(value, dtype=float)
        if a.size == 0:
            return "zero", 0.0
        j = int(rng.integers(0, a.size))
        a.flat[j] = np.nextafter(a.flat[j], np.inf) if np.isfinite(a.flat[j]) else 0.0
        return pick, a
    return pick, {"empty-string": "", "long-string": "y" * 5000, "zero": 0, "minus-one": -1,
                  "nan": np.nan, "huge": 1e308, "array": np.arange(3.0), "bool": np.bool_(True),
                  "string-array": np.array(["a", "b"], dtype=object)}[pick]


def _structure_mutation(kind: str, rng, cat: Catalog, src: Path, dst: Path) -> str:
    import h5py

    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        if kind == "delete-dataset":
            path = cat.datasets[int(rng.integers(0, len(cat.datasets)))]
            del f[path]
            return path
        if kind in ("delete-attribute", "change-attribute"):
            obj, name = cat.attributes[int(rng.integers(0, len(cat.attributes)))]
            where = f"{obj.rstrip('/')}@{name}" if obj != "/" else f"/@{name}"
            if kind == "delete-attribute":
                del f[obj].attrs[name]
                return where
            pick, value = _other_value(rng, f[obj].attrs[name])
            if isinstance(value, np.ndarray) and value.dtype == object:
                f[obj].attrs.create(name, value, dtype=h5py.string_dtype())
            else:
                f[obj].attrs[name] = value
            return f"{where} := {pick}"
        if kind == "swap-datasets":
            shapes: dict = {}
            for p in cat.datasets:
                shapes.setdefault((f[p].shape, f[p].dtype.str), []).append(p)
            same = [v for v in shapes.values() if len(v) > 1]
            pool = same[int(rng.integers(0, len(same)))] if rng.random() < 0.6 else cat.datasets
            a, b = (pool[j] for j in rng.choice(len(pool), 2, replace=False))
            f.move(a, "/__swap")
            f.move(b, a)
            f.move("/__swap", b)
            return f"{a} <-> {b}"
        path = cat.datasets[int(rng.integers(0, len(cat.datasets)))]
        ds = f[path]
        if kind == "rewrite-value":  # through HDF5: the chunk checksum is recomputed
            if h5py.check_string_dtype(ds.dtype):
                _, value = _other_value(rng, ds.asstr()[()])
                if not isinstance(value, str):
                    value = ds.asstr()[()] + " "
                ds[()] = value
                return f"{path} := edited string"
            old = ds[()]
            if np.size(old) == 0:
                return f"{path}: empty, left as is"
            new = np.array(old, dtype=float)
            j = int(rng.integers(0, new.size))
            new.flat[j] = np.nextafter(new.flat[j], np.inf) if np.isfinite(new.flat[j]) else 0.0
            if ds.dtype.kind in "iu":
                new = np.array(old)
                new.flat[j] += 1
            ds[()] = new
            return f"{path}[{j}] := next value"
        if kind == "retype-dataset":
            data, attrs = ds[()], dict(ds.attrs)
            new = ["<f4", "<i4", ">f8", "string", "compound"][int(rng.integers(0, 5))]
            del f[path]
            kw = {"chunks": True, "fletcher32": True} if np.ndim(data) and np.size(data) else {}
            if new == "string":
                out = f.create_dataset(path, data=str(data), dtype=h5py.string_dtype())
            elif new == "compound":
                comp = np.zeros(np.shape(data), dtype=[("re", "<f8"), ("im", "<f8")])
                out = f.create_dataset(path, data=comp, **kw)
            elif isinstance(data, bytes) or np.asarray(data).dtype.kind not in "biuf":
                out = f.create_dataset(path, data=np.zeros(3, dtype=new), **kw)
            else:
                out = f.create_dataset(path, data=np.asarray(data).astype(new), **kw)
            for k, v in attrs.items():
                out.attrs[k] = v
            return f"{path} as {new}"
    raise ValueError(kind)


def draw_kind(rng) -> str:
    names = list(KINDS)
    w = np.array([KINDS[k] for k in names], dtype=float)
    return names[int(rng.choice(len(names), p=w / w.sum()))]


def mutate(cat: Catalog, src, dst, seed: int, index: int) -> tuple[str, str]:
    """Write mutation ``index`` of ``seed`` of the original ``src`` (mapped by ``cat``) to ``dst``.

    Returns
    -------
    kind, description : str
    """
    rng = np.random.default_rng([seed, index])
    kind = draw_kind(rng)
    dst = Path(dst)
    with np.errstate(all="ignore"):  # casting NaN to an integer type is a wanted corruption
        if kind in ("delete-dataset", "delete-attribute", "change-attribute", "swap-datasets",
                    "rewrite-value", "retype-dataset"):
            return kind, _structure_mutation(kind, rng, cat, Path(src), dst)
        return kind, _bytes_mutation(kind, rng, cat, dst)
