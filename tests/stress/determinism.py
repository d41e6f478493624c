"""Issue 7, item 8: the same config built by separate ``bankc build`` processes, with different
PYTHONHASHSEED, TZ and --jobs, gives the same content digest (root attribute
``content_digest``, see ``bankc/format.py``).

The build time and library versions (``/provenance@created_utc`` and the ``*_version``
attributes) are outside the digest by the format's definition (``digest=False`` in
``bankc.format.LAYOUT``), so the files' bytes may differ while the digests agree; the script
reports both, and also re-hashes every file with plain h5py (``helpers.h5.read_bank_h5``).

    python -m tests.stress.determinism                      # the embedded paper config
    python -m tests.stress.determinism --config examples/tuned.toml --runs 4
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .configs import BANKC, ROOT, cli_env

#: (PYTHONHASHSEED, TZ, jobs) of each run; TZ strings in POSIX form need no tz database.
VARIANTS = [("0", "UTC0", 1), ("12345", "NPT-5:45", 2), ("random", "HST10", 3),
            ("4294967295", "AAA+14BBB-2,M3.5.0,M10.5.0", 2)]


def build(config: str | None, out: Path, hashseed: str, tz: str, jobs: int, timeout: float):
    """One ``bankc build`` process; returns (seconds, stderr tail)."""
    env = cli_env()
    env.update(PYTHONHASHSEED=hashseed, TZ=tz)
    cmd = [*BANKC, "build", *([config] if config else []), "-o", str(out), "--jobs", str(jobs),
           "--quiet"]
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    if p.returncode != 0:
        raise RuntimeError(f"bankc build exited {p.returncode}: {p.stderr[-2000:]}")
    return time.perf_counter() - t


def describe(path: Path) -> dict:
    """The stored digest, a recomputed one (plain h5py), the file's sha256 and build time."""
    import h5py

    from bankc import format as fmt

    sys.path.insert(0, str(ROOT / "tests"))
    from helpers.h5 import read_bank_h5

    vals, root = read_bank_h5(path)
    items = [p.decode() if isinstance(p, bytes) else str(p) for p in root[fmt.ATTR_DIGEST_ITEMS]]
    with h5py.File(path, "r") as f:
        created = f["provenance"].attrs.get("created_utc")
    return {"stored": root[fmt.ATTR_DIGEST], "recomputed": fmt.canonical_digest(vals, items),
            "file_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
            "created_utc": created.decode() if isinstance(created, bytes) else str(created),
            "items": items}


def run(config: str | None, variants, timeout: float = 1800.0):
    """Build once per variant in a fresh process; returns one row per build."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, (seed, tz, jobs) in enumerate(variants):
            out = Path(tmp) / f"bank{i}.h5"
            sec = build(config, out, seed, tz, jobs, timeout)
            rows.append({"PYTHONHASHSEED": seed, "TZ": tz, "jobs": jobs, "seconds": round(sec, 1),
                         **describe(out)})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None, help="TOML config (default: the embedded paper config)")
    ap.add_argument("--runs", type=int, default=3, choices=range(2, len(VARIANTS) + 1))
    ap.add_argument("--quick", action="store_true", help="a 4 x 3 grid with the Hamiltonian solver")
    a = ap.parse_args(argv)
    config = a.config
    tmpcfg = None
    if a.quick:
        from bankc.compile.config import default_config_text

        tmpcfg = tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False)
        tmpcfg.write(default_config_text().replace("roll_count = 10", "roll_count = 4")
                     .replace("pitch_count = 10", "pitch_count = 3")
                     .replace('solver = "sdp"', 'solver = "hamiltonian"'))
        tmpcfg.close()
        config = tmpcfg.name
    rows = run(config, VARIANTS[:a.runs])
    if tmpcfg:
        Path(tmpcfg.name).unlink()
    print(f"config: {a.config or ('4 x 3 quick grid' if a.quick else 'embedded paper config')}; "
          f"{len(rows)} separate `bankc build` processes")
    head = f"{'PYTHONHASHSEED':>14} {'TZ':>26} {'jobs':>4} {'s':>6}  {'content digest (stored)':<20} {'recomputed':<12} {'file sha256':<12} created_utc"
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['PYTHONHASHSEED']:>14} {r['TZ']:>26} {r['jobs']:>4} {r['seconds']:>6}  "
              f"{r['stored'][:20]:<20} {r['recomputed'][:12]:<12} {r['file_sha256'][:12]:<12} {r['created_utc']}")
    same = len({r["stored"] for r in rows}) == 1 and all(r["stored"] == r["recomputed"] for r in rows)
    print(f"\ncontent digests identical: {'yes' if same else 'NO'} ({len(rows[0]['items'])} digested items); "
          f"file bytes identical: {'yes' if len({r['file_sha256'] for r in rows}) == 1 else 'no'} "
          "(the build time and library versions are stored outside the digest)")
    print(json.dumps({"runs": len(rows), "digests": len({r['stored'] for r in rows}), "same": same}))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
