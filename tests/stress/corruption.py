"""Item 1: the corruption corpus. Seeded mutations of a bank, each loaded in a worker process.

Every mutation must end in one of the accepted classes:

* ``rejected:<BankError subclass>``: load_bank refused the file (nothing reached a controller);
* ``identical``: it loaded, and every array and attribute of the Bank, digest included,
  equals the original's (the mutation missed the content: free space, ``doc`` attributes,
  unread provenance, a swap of two equal arrays, ...);
* ``identical-version-label``: the same, but the root attribute ``format_version`` now names
  another minor version of the supported major (it is not digested; load_bank reads any
  1.x by design, with a BankVersionWarning when it is newer than its own); the
  ``format_version`` of the Bank is the only field that differs;

and never in a failure class: ``silent-wrong`` (loaded, content differs), ``other-exception``
(not a BankError), ``crash`` (the worker died), ``hang`` (no answer within the timeout).

Run::

    python -m tests.stress.corruption --n 10000 --seed 7 --workers 2 --out benchmarks/results/reliability-corruption.txt
"""

from __future__ import annotations

import shutil
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from . import mutations
from .common import PAPER_BANK, publish, script_parser, table
from .pool import LoadPool

FAILURES = ("silent-wrong", "other-exception", "crash", "hang")


@dataclass
class CampaignResult:
    """Counts of one campaign.

    Attributes
    ----------
    n, seed, workers : int
    seconds : float
    by_class : Counter
        Outcome class -> count (``rejected:BankCorruptError``, ``identical``, ``crash``, ...).
    by_kind : dict
        Mutation kind -> Counter of outcome classes.
    failures : list of (index, kind, description, outcome, detail)
        Every mutation in a failure class.
    restarts : int
        Workers restarted after a crash or hang.
    """

    n: int
    seed: int
    workers: int
    seconds: float = 0.0
    by_class: Counter = field(default_factory=Counter)
    by_kind: dict = field(default_factory=dict)
    failures: list = field(default_factory=list)
    restarts: int = 0

    def count(self, name: str) -> int:
        """Mutations whose class is ``name`` or starts with ``name:``."""
        return sum(v for k, v in self.by_class.items() if k == name or k.startswith(name + ":"))

    def report(self) -> str:
        rows = [(k, v) for k, v in sorted(self.by_class.items())]
        for name in ("rejected", "identical") + FAILURES:
            rows.append((f"total {name}", self.count(name)))
        kinds = sorted(self.by_kind)
        short = ["rejected", "identical", *FAILURES]
        krows = [(k, sum(self.by_kind[k].values()),
                  *(sum(v for c, v in self.by_kind[k].items() if c.split(":")[0] == s
                        or (s == "identical" and c.startswith("identical"))) for s in short))
                 for k in kinds]
        lines = [f"corruption corpus: {self.n} mutations of {PAPER_BANK.relative_to(PAPER_BANK.parents[1])}, "
                 f"seed {self.seed}, {self.workers} workers, {self.seconds:.1f} s, "
                 f"{self.restarts} worker restarts", "", table(rows, ("outcome", "count")), "",
                 table(krows, ("mutation kind", "tried", *short))]
        if self.failures:
            lines += ["", "failures (index, kind, mutation, outcome, detail):"]
            lines += [f"  {i} {k} {d!r} {o} {det}" for i, k, d, o, det in self.failures]
        return "\n".join(lines)


def outcome_class(res: dict) -> str:
    """Campaign class of one worker answer."""
    kind = res["outcome"]
    if kind == "rejected":
        return f"rejected:{res['detail']}"
    if kind == "different":
        return "silent-wrong"
    if kind == "exception":
        return f"other-exception:{res['detail']}"
    return kind  # identical, identical-version-label, crash, hang


def run_campaign(n: int, seed: int, workers: int = 2, *, bank=PAPER_BANK, timeout: float = 10.0,
                 keep=None, start: int = 0) -> CampaignResult:
    """Mutate ``bank`` ``n`` times (mutations ``start .. start+n-1`` of ``seed``), load each.

    Parameters
    ----------
    keep : path, optional
        Folder to keep the files of failing mutations in.
    """
    out = CampaignResult(n=n, seed=seed, workers=workers)
    cat = mutations.catalog(bank)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bankc-corrupt-") as scratch, \
            LoadPool(bank, workers=workers, timeout=timeout) as pool:

        def tasks():
            for i in range(start, start + n):
                dst = Path(scratch) / f"m{i}.h5"
                kind, what = mutations.mutate(cat, bank, dst, seed, i)
                yield i, str(dst), (kind, what, dst)

        def done(i, payload, res):
            kind, what, dst = payload
            cls = outcome_class(res)
            out.by_class[cls] += 1
            out.by_kind.setdefault(kind, Counter())[cls] += 1
            if cls.split(":")[0] in FAILURES:
                out.failures.append((i, kind, what, cls, res.get("message", res.get("detail", ""))))
                if keep is not None:
                    Path(keep).mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(dst, Path(keep) / dst.name)
            dst.unlink(missing_ok=True)

        pool.run(tasks(), done)
        out.restarts = pool.restarts
    out.seconds = time.perf_counter() - t0
    return out


def main(argv=None) -> int:
    ap = script_parser(__doc__, n=(10000, "mutations"))
    ap.add_argument("--workers", type=int, default=2, help="load worker processes (default 2)")
    ap.add_argument("--start", type=int, default=0, help="index of the first mutation")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds per load before a hang")
    ap.add_argument("--keep", type=Path, help="folder for the files of failing mutations")
    args = ap.parse_args(argv)
    res = run_campaign(args.n, args.seed, args.workers, timeout=args.timeout, keep=args.keep,
                       start=args.start)
    publish(res.report(), "corruption", argv, args.out)
    return 1 if any(res.count(f) for f in FAILURES) else 0


if __name__ == "__main__":
    sys.exit(main())
