"""Item 4: processes reading a bank while ``bankc build`` replaces it in place, several times.

``write_bank`` writes a temporary file and moves it over the target with ``os.replace``,
so a reader opening the path gets the old inode or the new one, never a mix: every load
must succeed with the content digest of one of the two banks. Readers run ``load_bank``
(which opens with HDF5 file locking off), plus one that opens the file the way other
tools do, with locking on and the file held open: neither side may see a lock error
(the writer never opens the target, only its own temporary file).

Run::

    python -m tests.stress.readers --readers 3 --rebuilds 10 --out benchmarks/results/reliability-readers.txt
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from .common import TwoBanks, build_command, child, publish, script_parser, table, two_banks


@dataclass
class ReadersResult:
    """Counts of one run.

    Attributes
    ----------
    loads : Counter
        ``load_bank`` outcomes over all readers: ``bank a`` / ``bank b`` / error text.
    opens : Counter
        Locking h5py reader: ``ok`` or error text.
    builds : list of int
        Exit codes of the in-place rebuilds.
    replacements : int
        Rebuilds that changed the target's inode.
    """

    readers: int
    rebuilds: int
    loads: Counter = field(default_factory=Counter)
    opens: Counter = field(default_factory=Counter)
    builds: list = field(default_factory=list)
    build_errors: list = field(default_factory=list)
    replacements: int = 0
    seconds: float = 0.0

    @property
    def failed_loads(self) -> int:
        return sum(v for k, v in self.loads.items() if not k.startswith("bank "))

    @property
    def failed_opens(self) -> int:
        return sum(v for k, v in self.opens.items() if k != "ok")

    def report(self) -> str:
        rows = [(f"load_bank: {k}", v) for k, v in sorted(self.loads.items())]
        rows += [(f"h5py, locking on: {k}", v) for k, v in sorted(self.opens.items())]
        rows += [("total loads", sum(self.loads.values())), ("failed loads (torn, lock, other)", self.failed_loads),
                 ("total locking opens", sum(self.opens.values())), ("failed locking opens", self.failed_opens)]
        return "\n".join([
            f"readers during replacement: {self.readers} load_bank readers + 1 locking h5py reader, "
            f"{self.rebuilds} in-place rebuilds of a 3x3 bank, {self.seconds:.1f} s", "",
            table(rows, ("outcome", "count")), "",
            f"rebuilds: exit codes {Counter(self.builds)}, target replaced {self.replacements} times"
            + (f"; errors: {self.build_errors}" if self.build_errors else "")])


def run_readers(readers: int = 3, rebuilds: int = 10, banks: TwoBanks | None = None,
                workdir=None) -> ReadersResult:
    """Rebuild a bank ``rebuilds`` times in place under ``readers`` + 1 reading processes.

    ``banks``: the two tiny banks (built here when None).
    """
    out = ReadersResult(readers=readers, rebuilds=rebuilds)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bankc-readers-", dir=workdir) as tmp:
        work = Path(tmp)
        target, stop = work / "bank.h5", work / "stop"
        banks = banks or two_banks(work)
        configs = banks.configs
        names = {d: f"bank {n}" for d, n in zip(banks.digests, "ab")}
        shutil.copyfile(banks.paths[0], target)
        procs = [child([sys.executable, "-m", "stress._reader", str(target), str(stop), how], banks.src,
                       stdout=subprocess.PIPE, text=True)
                 for how in ["load_bank"] * readers + ["h5py"]]
        try:
            for p in procs:
                if json.loads(p.stdout.readline() or "{}").get("ready") is not True:
                    raise RuntimeError("a reader did not start")
            for i in range(rebuilds):
                inode = target.stat().st_ino
                res = child(build_command(configs[(i + 1) % 2], target), banks.src, wait=True,
                            capture_output=True, text=True)
                out.builds.append(res.returncode)
                if res.returncode:
                    out.build_errors.append(res.stderr.strip()[-300:])
                out.replacements += target.stat().st_ino != inode
        finally:
            stop.touch()
            for p, how in zip(procs, ["load_bank"] * readers + ["h5py"]):
                counts = json.loads(p.stdout.readline() or "{}")
                p.wait()
                p.stdout.close()
                for k, v in counts.items():
                    if how == "h5py":
                        out.opens[k] += v
                    else:
                        key = names.get(k[3:], k) if k.startswith("ok ") else k
                        out.loads[key] += v
    out.seconds = time.perf_counter() - t_start
    return out


def main(argv=None) -> int:
    ap = script_parser(__doc__)
    ap.add_argument("--readers", type=int, default=3, help="load_bank reader processes (default 3)")
    ap.add_argument("--rebuilds", type=int, default=10, help="in-place rebuilds (default 10)")
    args = ap.parse_args(argv)
    res = run_readers(args.readers, args.rebuilds)
    publish(res.report(), "readers", argv, args.out)
    ok = not res.failed_loads and not res.failed_opens and set(res.builds) == {0}
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
