"""A bank file read with plain h5py, independent of bankc's reader (``bankc.runtime``)."""

from __future__ import annotations


def read_bank_h5(path):
    """Every layout item of a bank, read with plain h5py (independent of bankc's reader).

    Returns
    -------
    values : dict
        Layout path -> value (str for strings).
    root : dict
        Root attributes.
    """
    import h5py

    from bankc import format as fmt

    vals = {}
    with h5py.File(path, "r") as f:
        for it in fmt.LAYOUT:
            obj, attr = fmt.split_path(it.path)
            if obj not in f:
                continue
            if attr is None:
                v = f[obj][()]
            elif attr in f[obj].attrs:
                v = f[obj].attrs[attr]
            else:
                continue
            vals[it.path] = v.decode() if isinstance(v, bytes) else v
        root = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
    return vals, root
