"""Ctrl-C during ``bankc build --jobs 2``, at seeded random moments, with both gap solvers.

Each trial starts ``python -m bankc build -o OUT --jobs 2 --solver S`` (the embedded paper
config: 100 models, pruned gap matrix) in a session of its own, as a terminal starts a
foreground job, with OUT holding a previous bank (a copy of ``banks/tuned.h5``), and sends
SIGINT to the job's process group (what Ctrl-C does) at a moment drawn uniformly over the
duration of an uninterrupted build with that solver, measured first. In every other trial
a second SIGINT follows 0.05-0.5 s later: Ctrl-C pressed again during the shutdown.

Checked in each trial: the exit code (130); stderr ends with the one line
``bankc: interrupted`` and holds no traceback (nor ``Exception ignored``,
``KeyboardInterrupt``); no process of the job is left once it exited (every process of
its process group, read from /proc every 10 ms while it runs and after); the seconds from
the first SIGINT until the build and all its workers are gone; OUT byte for byte the
previous bank, or the complete new bank when the interrupt came after the replacement
(``load_bank`` and the digest of the uninterrupted build); no temporary file left. A build
that ended before its SIGINT took effect (exit 0, the new bank) is counted apart.

Run::

    python -m tests.stress.interrupts --n 100 --seed 7 --out benchmarks/results/reliability-interrupts.txt
"""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .common import ROOT, child_env, digest_of, publish, script_parser, table, temp_files

SOLVERS = ("sdp", "hamiltonian")
PREVIOUS_BANK = ROOT / "banks" / "tuned.h5"
#: The acceptance figure: seconds from Ctrl-C until the build and every worker are gone.
TARGET_S = 2.0
#: Seconds between looks at the job's processes.
POLL_S = 0.01
#: Seconds a job may take to end after its SIGINT before it counts as hung (and is killed).
HANG_S = 30.0
#: What must not appear on stderr.
TRACEBACK_MARKS = ("Traceback", "Exception ignored", "KeyboardInterrupt")


def build_argv(out: Path, solver: str) -> list:
    """``bankc build -o OUT --jobs 2 --solver S`` through ``python -m bankc`` (the script's entry)."""
    return [sys.executable, "-m", "bankc", "build", "-o", os.fspath(out), "--jobs", "2",
            "--solver", solver]


def group_processes(pgid: int) -> dict:
    """{pid: (state, ppid)} of the live processes of process group ``pgid`` (/proc; zombies
    count as gone: they have ended and only wait to be reaped)."""
    out = {}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as fh:
                stat = fh.read().decode("ascii", "replace")
        except OSError:
            continue
        fields = stat[stat.rfind(")") + 2:].split()  # after "pid (comm) "
        state, ppid, pgrp = fields[0], int(fields[1]), int(fields[2])
        if pgrp == pgid and state not in "ZX":
            out[int(name)] = (state, ppid)
    return out


@dataclass
class Trial:
    """One interrupted build."""

    solver: str
    delay: float            # s from the start to the first SIGINT
    second: float | None    # s from the first to the second SIGINT (None: one only)
    returncode: int | None = None
    exit_s: float | None = None      # first SIGINT -> the build process exited
    gone_s: float | None = None      # first SIGINT -> no process of the job left
    workers_seen: int = 0
    orphans: list = field(default_factory=list)  # (pid, ppid) alive HANG_S after the exit
    stderr: str = ""
    output: str = ""        # "previous bank", "new bank", "damaged: ..."
    temp_left: int = 0
    second_sent: bool = False

    @property
    def finished_first(self) -> bool:
        """The build ended before its SIGINT took effect."""
        return self.returncode == 0 and self.output == "new bank"

    @property
    def tail(self) -> list:
        return [ln for ln in self.stderr.splitlines() if ln.strip()]

    @property
    def traceback(self) -> bool:
        return any(m in self.stderr for m in TRACEBACK_MARKS)

    @property
    def one_line(self) -> bool:
        """stderr ends with ``bankc: interrupted``, written once."""
        return bool(self.tail) and self.tail[-1] == "bankc: interrupted" and \
            self.stderr.count("bankc: interrupted") == 1

    @property
    def stage(self) -> str:
        """Where the build was: the last stage line before the interrupt."""
        lines = [ln for ln in self.tail if ln != "bankc: interrupted"]
        if not lines:
            return "starting (imports, config)"
        last = lines[-1]
        for mark, name in (("nugap pairs", "gap matrix (workers)"), ("linearize:", "gap matrix (workers)"),
                           ("envelope:", "linearize"), ("gap matrix:", "reduce"),
                           ("reduce", "condense"), ("condense:", "step timing"),
                           ("step timing:", "write and summary")):
            if last.startswith(mark) or mark in last.split("[")[0]:
                return name
        return f"after {last[:30]!r}"

    @property
    def clean(self) -> bool:
        """Everything the campaign promises, for an interrupted build."""
        return (self.returncode == 130 and self.one_line and not self.traceback and not self.orphans
                and self.output in ("previous bank", "new bank") and self.temp_left == 0)


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def run_trial(folder: Path, solver: str, delay: float, second: float | None = None, *,
              new_digest: str | None = None, after_workers: bool = False) -> Trial:
    """Build into ``folder/out.h5`` (a copy of the previous bank) and interrupt it.

    ``delay``: seconds after the start (after the first worker process appears when
    ``after_workers``) of the first SIGINT; ``second``: seconds after it of another one.
    ``new_digest``: the uninterrupted build's content digest (to recognize the new bank).
    """
    out = folder / "out.h5"
    shutil.copyfile(PREVIOUS_BANK, out)
    previous = _sha256(out)
    trial = Trial(solver, delay, second)
    err_path = folder / "stderr.txt"
    with open(err_path, "wb") as err:
        proc = subprocess.Popen(build_argv(out, solver), cwd=ROOT, env=child_env(), stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=err, start_new_session=True)
    pgid = proc.pid
    seen: set = set()
    t0 = time.perf_counter()
    t_int = workers_at = None
    while proc.poll() is None:
        now = time.perf_counter()
        seen.update(p for p in group_processes(pgid) if p != proc.pid)
        if workers_at is None and seen:
            workers_at = now
        if t_int is None:
            base = workers_at if after_workers else t0
            if base is not None and now - base >= delay:
                os.killpg(pgid, signal.SIGINT)
                t_int = time.perf_counter()
        elif second is not None and not trial.second_sent and now - t_int >= second:
            try:
                os.killpg(pgid, signal.SIGINT)
                trial.second_sent = True
            except ProcessLookupError:  # every process of the job has ended
                pass
        elif now - t_int > HANG_S:
            break
        time.sleep(POLL_S)
    if t_int is None:  # the build ended before its moment came
        t_int = time.perf_counter()
    try:
        proc.wait(timeout=max(0.0, HANG_S - (time.perf_counter() - t_int)))
    except subprocess.TimeoutExpired:
        pass
    trial.exit_s = time.perf_counter() - t_int if proc.returncode is not None else None
    trial.returncode = proc.returncode
    while True:  # until no process of the job is left, or HANG_S after the exit
        left = group_processes(pgid)
        seen.update(left)
        if not left:
            trial.gone_s = time.perf_counter() - t_int
            break
        if time.perf_counter() - t_int > HANG_S + 1.0:
            trial.orphans = sorted((pid, ppid) for pid, (_, ppid) in left.items())
            for pid in left:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            break
        time.sleep(POLL_S)
    if proc.returncode is None:  # hung: the process itself is an orphan of the campaign now
        proc.kill()
        proc.wait()
    seen.discard(proc.pid)
    trial.workers_seen = len(seen)
    trial.stderr = err_path.read_text("utf-8", "replace")
    if not out.exists():
        trial.output = "damaged: missing"
    elif _sha256(out) == previous:
        trial.output = "previous bank"
    else:
        digest, error = digest_of(out)
        trial.output = ("new bank" if digest is not None and digest == new_digest
                        else f"damaged: {error or 'another digest'}")
    trial.temp_left = len(temp_files(out))
    return trial


def reference_build(folder: Path, solver: str) -> tuple[float, str]:
    """(seconds, content digest) of an uninterrupted build with ``solver``."""
    out = folder / f"reference-{solver}.h5"
    t0 = time.perf_counter()
    res = subprocess.run(build_argv(out, solver), cwd=ROOT, env=child_env(), capture_output=True)
    seconds = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"the reference build with {solver} failed: {res.stderr.decode()[-2000:]}")
    digest, error = digest_of(out)
    if digest is None:
        raise RuntimeError(f"the reference bank does not load: {error}")
    return seconds, digest


@dataclass
class Campaign:
    n: int
    seed: int
    reference: dict = field(default_factory=dict)   # solver -> (seconds, digest)
    trials: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def interrupted(self) -> list:
        return [t for t in self.trials if not t.finished_first]

    def report(self) -> str:
        ref = ", ".join(f"{s} {sec:.1f} s" for s, (sec, _) in self.reference.items())
        head = (f"interrupts: {len(self.trials)} Ctrl-C (SIGINT to the process group) of `bankc build --jobs 2` "
                f"(embedded paper config, 100 models), seed {self.seed}, {self.seconds:.0f} s; "
                f"moments uniform over an uninterrupted build ({ref}); a second Ctrl-C 0.05-0.5 s later "
                "in every other trial")
        rows = []
        for solver in SOLVERS:
            ts = [t for t in self.trials if t.solver == solver]
            if not ts:
                continue
            it = [t for t in ts if not t.finished_first]
            gone = [t.gone_s for t in it if t.gone_s is not None]
            rows.append((solver, len(ts), len(ts) - len(it), len(it),
                         sum(t.returncode == 130 for t in it),
                         sum(t.one_line and not t.traceback for t in it),
                         sum(bool(t.orphans) for t in it),
                         sum(g <= TARGET_S for g in gone),
                         f"{statistics.median(gone):.2f}" if gone else "-",
                         f"{max(gone):.2f}" if gone else "-",
                         sum(t.output == "previous bank" for t in it),
                         sum(t.output == "new bank" for t in it),
                         sum(t.output.startswith("damaged") for t in it),
                         sum(t.temp_left for t in it)))
        lines = [head, "", table(rows, ("solver", "trials", "ended first", "interrupted", "exit 130",
                                        "one line, no traceback", "with orphans", f"gone <= {TARGET_S:g} s",
                                        "median s", "max s", "out: previous", "out: new", "damaged",
                                        "temp files left"))]
        second = [t for t in self.interrupted if t.second is not None]
        lines += ["", f"second Ctrl-C during the shutdown: {sum(t.second_sent for t in second)} delivered "
                      f"(of {len(second)} trials that had one; the others had ended before it), "
                      f"{sum(t.clean for t in second)} of {len(second)} clean"]
        stages = Counter((t.solver, t.stage) for t in self.interrupted)
        lines += ["", table([(s, st, c) for (s, st), c in sorted(stages.items())],
                            ("solver", "where the Ctrl-C landed", "trials"))]
        bad = [t for t in self.interrupted if not t.clean or (t.gone_s or HANG_S) > TARGET_S]
        lines += ["", f"trials outside the promise: {len(bad)}"]
        for t in bad[:20]:
            lines.append(f"  {t.solver} at {t.delay:.2f} s (+{t.second}): exit {t.returncode}, gone "
                         f"{t.gone_s}, orphans {t.orphans}, output {t.output}, stderr tail {t.tail[-3:]}")
        return "\n".join(lines)


def run_campaign(n: int, seed: int, workdir=None, progress=None) -> Campaign:
    """``n`` trials (half per solver, alternating), moments seeded by ``seed``."""
    out = Campaign(n, seed)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bankc-intr-", dir=workdir) as tmp:
        work = Path(tmp)
        for solver in SOLVERS:
            out.reference[solver] = reference_build(work, solver)
        for i in range(n):
            rng = np.random.default_rng([seed, i])
            solver = SOLVERS[i % 2]
            total = out.reference[solver][0]
            delay = float(rng.uniform(0.0, total))
            second = float(rng.uniform(0.05, 0.5)) if (i // 2) % 2 else None
            folder = work / f"t{i}"
            folder.mkdir()
            trial = run_trial(folder, solver, delay, second, new_digest=out.reference[solver][1])
            out.trials.append(trial)
            shutil.rmtree(folder)
            if progress:
                progress(i, trial)
    out.seconds = time.perf_counter() - t_start
    return out


def main(argv=None) -> int:
    ap = script_parser(__doc__, n=(100, "interrupts"))
    args = ap.parse_args(argv)

    def say(i, t):
        print(f"[{i + 1}/{args.n}] {t.solver} at {t.delay:.2f} s: exit {t.returncode}, gone {t.gone_s}, "
              f"{t.stage}, {t.output}", file=sys.stderr, flush=True)

    res = run_campaign(args.n, args.seed, progress=say)
    publish(res.report(), "interrupts", argv, args.out)
    ok = all(t.clean and t.gone_s is not None and t.gone_s <= TARGET_S for t in res.interrupted)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
