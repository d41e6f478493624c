"""Instructions per function of a harness run, from QEMU's execution log.

QEMU translates guest code into blocks (TBs); with ``-d in_asm`` it prints each block's
instructions when it translates it, with ``-d exec,nochain`` one line per block executed,
naming the function the block starts in. Summing each executed block's instruction count by
that name gives an exact profile of whole blocks (a block that runs into a second function
is counted to the first; a block QEMU rewinds at a timer read is counted in full: a few
instructions per step). The log is large (about 30 bytes per instruction): profile tens of
steps, not thousands.
"""

from __future__ import annotations

import collections
import re
import subprocess
import tempfile
from pathlib import Path

from benchmarks.mcu import qemu, toolchain

__all__ = ["profile_build", "library_functions"]

_TRACE = re.compile(r"Trace \d+: (0x[0-9a-f]+) \[[0-9a-f]+/[0-9a-f]+/[0-9a-f]+/[0-9a-f]+\] ?(\S*)")


def library_functions(build) -> set:
    """Names of the functions (static ones too) defined in the library's three objects."""
    nm = toolchain.find_tools()["nm"]
    names = set()
    for obj in build.library_objects:
        out = subprocess.run([nm, str(Path(build.elf).parent / obj)], capture_output=True, text=True,
                             check=True).stdout
        names.update(p[2] for p in (ln.split() for ln in out.splitlines()) if len(p) == 3 and p[1] in "tT")
    return names


def _count(log: Path, start: set) -> collections.Counter:
    sizes: dict = {}
    counts: collections.Counter = collections.Counter()
    n, fresh, started = 0, False, False
    with open(log, errors="replace") as f:
        for ln in f:
            if ln.startswith("IN:"):
                n, fresh = 0, True
            elif ln.startswith("0x") and ":  " in ln:
                n += 1
            elif ln.startswith("Trace"):
                m = _TRACE.match(ln)
                if m is None:
                    continue
                host, fn = m.group(1), m.group(2) or "?"
                if fresh:                        # a block's first execution follows its IN: listing
                    sizes[host], fresh = n, False
                started = started or fn in start
                if started:
                    counts[fn] += sizes[host]
    return counts


def profile_build(build, x, x_ref, thrust=None, *, no_thrust=None, timeout_s: float = 1800.0) -> dict:
    """Run a trace with QEMU's execution log; instructions by function from the first step on.

    Returns
    -------
    dict
        ``functions``: name -> instructions (every function, the harness's and libc's
        included); ``library``: the same restricted to the library's functions;
        ``steps``: records run.
    """
    p = build.prefix
    with tempfile.TemporaryDirectory(prefix="bankc-mcu-prof-") as tmp:
        wd = Path(tmp)
        n = qemu.write_trace(wd / "in.bin", build.precision, x, x_ref, thrust, no_thrust)
        cmd = qemu.qemu_command(build.target.machine, Path(build.elf).resolve(), ["harness", "in.bin", "out.bin"])
        cmd[-2:-2] = ["-d", "exec,nochain,in_asm", "-D", str(wd / "exec.log")]
        res = subprocess.run(cmd, cwd=wd, capture_output=True, text=True, timeout=timeout_s)
        if res.returncode != 0:
            raise qemu.HarnessError(f"profiled run exited {res.returncode}: {res.stderr[-2000:]}")
        counts = _count(wd / "exec.log", {f"{p}_step", f"{p}_step_thrust"})
    lib = library_functions(build)
    return dict(functions=dict(counts), library={k: v for k, v in counts.items() if k in lib}, steps=n)
