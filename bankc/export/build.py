"""Export stage 4: a C compiler on an export folder (static library, programs, footprint).

Used by ``bankc export`` (the measured footprint), the C backend of the runtime and the
tests. The compiler is ``$CC``, else the first of ``cc``, ``gcc``, ``clang`` on the PATH.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

from bankc.errors import BankcError

__all__ = ["CompileError", "find_compiler", "cache_dir", "STRICT", "OPT", "compile_program", "compile_object",
           "library_sources", "measure_footprint", "ALLOCATORS"]

#: Warnings the generated code is clean under.
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
#: Optimization of the step; no contraction into FMA, as numpy's arithmetic has none.
OPT = ["-O2", "-ffp-contract=off"]
_TIMEOUT_S = 600


class CompileError(BankcError, RuntimeError):
    """The C compiler failed or is absent."""


def cache_dir() -> Path:
    """bankc's cache folder (the compiled C backends): ``$BANKC_CACHE``, else
    ``$XDG_CACHE_HOME/bankc``, else ``~/.cache/bankc``."""
    if os.environ.get("BANKC_CACHE"):
        return Path(os.environ["BANKC_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "bankc"


def find_compiler() -> str | None:
    """The C compiler to use, or None."""
    env = os.environ.get("CC")
    if env and shutil.which(env.split()[0]):
        return env
    for name in ("cc", "gcc", "clang"):
        if shutil.which(name):
            return name
    return None


def library_sources(directory: Path, prefix: str) -> list[Path]:
    """The two C files of an export: the step, the bank's data."""
    d = Path(directory)
    return [d / f"{prefix}.c", d / f"{prefix}_data.c"]


def _run(cmd: list, cwd=None) -> subprocess.CompletedProcess:
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, timeout=_TIMEOUT_S)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CompileError(f"{cmd[0]}: {exc}") from None
    if res.returncode != 0:
        raise CompileError(f"`{' '.join(map(str, cmd))}` failed:\n{res.stderr[-4000:]}")
    return res


def compile_program(sources, output, *, flags=(), compiler: str | None = None, libs=("-lm",)) -> Path:
    """Compile and link ``sources`` into the program ``output``.

    Raises
    ------
    CompileError
        No compiler, or it failed (the message holds its diagnostics).
    """
    cc = compiler or find_compiler()
    if cc is None:
        raise CompileError("no C compiler found (set $CC)")
    cmd = cc.split() + list(flags) + [str(s) for s in sources] + ["-o", str(output)] + list(libs)
    _run(cmd)
    return Path(output)


def compile_object(source, output, *, flags=(), compiler: str | None = None) -> Path:
    """Compile one C file into the object ``output``."""
    cc = compiler or find_compiler()
    if cc is None:
        raise CompileError("no C compiler found (set $CC)")
    _run(cc.split() + ["-std=c99", *flags, "-c", str(source), "-o", str(output)])
    return Path(output)


def _sizes(obj: Path) -> tuple[int, int, int] | None:
    """(text, data, bss) of an object as ``size`` reports them (text holds the constants)."""
    tool = shutil.which("size")
    if tool is None:
        return None
    out = _run([tool, str(obj)]).stdout.splitlines()
    if len(out) < 2:
        return None
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return text, data, bss


def _undefined(obj: Path) -> list[str]:
    """The symbols an object needs from elsewhere (``nm -u``), or [] without nm."""
    tool = shutil.which("nm")
    if tool is None:
        return []
    return [line.split()[-1] for line in _run([tool, "-u", str(obj)]).stdout.splitlines() if line.strip()]


_PROBE = r"""
#include <stdio.h>
#include "{p}.h"
static {p}_workspace ws;
int main(void) {{
    {p}_settings s;
    {p}_default_settings(&s);
    if ({p}_init(&ws, &s) != 0) return 1;
    printf("%lu\n", (unsigned long)sizeof ws);
    return 0;
}}
"""

#: Library calls that allocate; the export calls none of them.
ALLOCATORS = ("malloc", "calloc", "realloc", "free", "aligned_alloc", "posix_memalign", "sbrk")


def measure_footprint(directory, prefix: str, *, compiler: str | None = None, opt=tuple(OPT)) -> dict:
    """Measured code size and workspace size of an export (this host, ``opt``), and the proof
    that it allocates nothing (no allocator among the symbols its objects need).

    Returns
    -------
    dict
        ``code_bytes`` (text of the step, None without ``size``), ``data_bytes`` (text of the
        bank's data object: its const arrays), ``workspace_bytes`` (sizeof the workspace),
        ``static_ram_bytes`` (data + bss of both objects), ``allocators`` (the allocating
        calls the objects need: empty), ``compiler``.
    """
    import tempfile

    cc = compiler or find_compiler()
    if cc is None:
        raise CompileError("no C compiler found (set $CC)")
    d = Path(directory)
    with tempfile.TemporaryDirectory(prefix="bankc-probe-") as tmp:
        t = Path(tmp)
        objs = []
        for src in library_sources(d, prefix):
            obj = t / (src.stem + ".o")
            _run(cc.split() + ["-std=c99", *opt, "-c", str(src), "-o", str(obj)])
            objs.append(obj)
        sizes = [_sizes(o) for o in objs]
        needed = sorted({s for o in objs for s in _undefined(o)})
        probe = t / "probe.c"
        probe.write_text(_PROBE.format(p=prefix))
        exe = t / "probe"
        _run(cc.split() + ["-std=c99", "-O2", f"-I{d}", str(probe)] + [str(o) for o in objs]
             + ["-o", str(exe), "-lm"])
        ws = int(_run([str(exe)]).stdout.split()[0])
    name = Path(cc.split()[0]).name
    version = _run(cc.split() + ["--version"]).stdout.splitlines()[0] if cc else ""
    m = re.search(r"(\d+\.\d+(\.\d+)?)", version)
    known = None not in sizes
    return dict(code_bytes=sizes[0][0] if known else None, data_bytes=sizes[1][0] if known else None,
                workspace_bytes=ws,
                static_ram_bytes=sum(sz[1] + sz[2] for sz in sizes) if known else None,
                allocators=[s for s in needed if s.lstrip("_") in ALLOCATORS],
                compiler=f"{name} {m.group(1)}" if m else name)
