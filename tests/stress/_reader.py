"""One reader of item 4 (run by :mod:`stress.readers`; not for direct use).

``python -m stress._reader BANK STOPFILE {load_bank|h5py}`` reads BANK over and over until
STOPFILE exists, then prints one JSON line of counts. ``load_bank`` counts each load by
content digest or error class; ``h5py`` opens the file as other tools do (HDF5 file locking
on, the default), reads ``/controllers/H`` and holds the file open for 5 ms, and counts
errors (a lock error would show here, and would block or fail the writer).
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections import Counter


def main(argv: list[str]) -> int:
    bank, stop, how = argv
    counts: Counter = Counter()
    first = True
    while not os.path.exists(stop):
        if how == "load_bank":
            from bankc.errors import BankError
            from bankc.runtime.read import load_bank

            try:
                counts["ok " + load_bank(bank).content_digest] += 1
            except BankError as exc:
                counts[f"{type(exc).__name__}: {exc}"[:200]] += 1
            except Exception as exc:  # counted, never hidden: a torn read may show up as anything
                counts[f"other {type(exc).__name__}: {exc}"[:200]] += 1
        else:
            import h5py

            try:
                with h5py.File(bank, "r") as f:
                    f["/controllers/H"][()]
                    time.sleep(0.005)
                counts["ok"] += 1
            except Exception as exc:
                counts[f"{type(exc).__name__}: {exc}"[:200]] += 1
        if first:
            print(json.dumps({"ready": True}), flush=True)
            first = False
    print(json.dumps(dict(counts)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
