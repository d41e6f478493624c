"""The cross toolchain: the two targets, the harness build, and its footprint from the linker map.

A build compiles the two C files of an export (``PREFIX.c``, ``PREFIX_data.c``) and the
harness (``harness.c``, ``startup.c``, ``semihost.c``,
``calib.c``) with the target's flags, and links them against newlib-nano with the board's
linker script. The footprint reads the map file, so every byte of the image is attributed
to one object: the library's two, the harness, or the toolchain's libc/libm/libgcc.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["HERE", "TARGETS", "Target", "ToolchainMissing", "BuildError", "Build", "find_tools",
           "library_precision", "build_harness", "build_calibration", "footprint", "CFLAGS",
           "HARNESS_CFLAGS", "LDFLAGS"]

HERE = Path(__file__).resolve().parent
#: Every C file: -O2 and no contraction into FMA (the Python runtime's arithmetic has none, as
#: bankc.export.build.OPT), one section per function and object so --gc-sections drops the unused.
CFLAGS = ["-std=c99", "-O2", "-ffp-contract=off", "-ffunction-sections", "-fdata-sections"]
#: The harness's own files are also held to warnings.
HARNESS_CFLAGS = ["-Wall", "-Wextra", "-Werror"]
#: newlib-nano, no crt0 (startup.c is the start), unused sections dropped, a map for footprint().
LDFLAGS = ["-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections"]
HARNESS_SOURCES = ("startup.c", "semihost.c", "calib.c")
APT_PACKAGES = "gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"
_TIMEOUT_S = 900


@dataclass(frozen=True)
class Target:
    """One QEMU board and its core.

    Attributes
    ----------
    name : str
        ``"m7"`` or ``"m4"``.
    machine : str
        QEMU's ``-M`` board.
    cpu_flags : tuple of str
        The compiler's core and FPU flags.
    precision : str
        The export's precision the core's FPU serves: ``"double"`` or ``"single"``.
    clock_hz : float
        The clock of the time estimate (a typical part with this core, not QEMU's).
    part : str
        What that clock is of.
    """

    name: str
    machine: str
    cpu_flags: tuple
    precision: str
    clock_hz: float
    part: str

    @property
    def linker_script(self) -> Path:
        return HERE / f"{self.machine}.ld"


TARGETS = {
    "m7": Target("m7", "mps2-an500",
                 ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb"),
                 "double", 480e6, "Cortex-M7 at 480 MHz (STM32H7 class)"),
    "m4": Target("m4", "mps2-an386",
                 ("-mcpu=cortex-m4", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard", "-mthumb"),
                 "single", 168e6, "Cortex-M4F at 168 MHz (STM32F4 class)"),
}


class ToolchainMissing(RuntimeError):
    """arm-none-eabi-gcc, its binutils or qemu-system-arm is not on the PATH."""


class BuildError(RuntimeError):
    """The cross compiler or linker failed (the message holds its diagnostics)."""


def find_tools() -> dict:
    """Paths of ``gcc``, ``size``, ``nm``, ``objdump`` (arm-none-eabi-) and ``qemu``.

    Raises
    ------
    ToolchainMissing
        Naming the missing programs and the Debian packages that bring them.
    """
    names = {"gcc": "arm-none-eabi-gcc", "size": "arm-none-eabi-size", "nm": "arm-none-eabi-nm",
             "objdump": "arm-none-eabi-objdump", "qemu": "qemu-system-arm"}
    tools = {key: shutil.which(exe) for key, exe in names.items()}
    missing = [names[k] for k, v in tools.items() if v is None]
    if missing:
        raise ToolchainMissing(f"{', '.join(missing)} not found on the PATH; on Debian 12: "
                               f"apt-get install -y {APT_PACKAGES}")
    return tools


def library_precision(lib_dir, prefix: str) -> str:
    """``"single"`` or ``"double"``: the ``PREFIX_SINGLE`` macro of the export's header."""
    header = Path(lib_dir) / f"{prefix}.h"
    if not header.is_file():
        raise FileNotFoundError(f"{header}: not an export of prefix {prefix!r}")
    m = re.search(rf"#define {prefix.upper()}_SINGLE (\d)", header.read_text(encoding="utf-8"))
    if m is None:
        raise ValueError(f"{header}: no {prefix.upper()}_SINGLE macro")
    return "single" if m.group(1) == "1" else "double"


@dataclass
class Build:
    """A linked harness: the ELF, its map, and what it was built from."""

    elf: Path
    map_file: Path
    lib_dir: Path
    target: Target
    prefix: str
    precision: str
    library_objects: dict = field(default_factory=dict)   # object file name -> role
    harness_objects: tuple = ()
    commands: list = field(default_factory=list)


def _run(cmd: list, cwd=None) -> subprocess.CompletedProcess:
    try:
        res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=cwd,
                             timeout=_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise BuildError(f"{cmd[0]} took more than {_TIMEOUT_S} s") from None
    if res.returncode != 0:
        raise BuildError(f"`{' '.join(map(str, cmd))}` failed:\n{res.stderr[-4000:]}")
    return res


def _compile(tools, target, src, obj, flags, commands) -> Path:
    cmd = [tools["gcc"], *target.cpu_flags, *CFLAGS, *flags, "-c", src, "-o", obj]
    commands.append(" ".join(map(str, cmd)))
    _run(cmd)
    return Path(obj)


def _link(tools, target, objs, elf, commands, stack_size, ram_limit=None) -> Path:
    map_file = Path(elf).with_suffix(".map")
    cmd = [tools["gcc"], *target.cpu_flags, *LDFLAGS, f"-Wl,-Map={map_file}", f"-L{HERE}",
           "-T", target.linker_script]
    if stack_size is not None:
        cmd.append(f"-Wl,--defsym=STACK_SIZE={int(stack_size)}")
    if ram_limit is not None:
        cmd.append(f"-Wl,--defsym=RAM_LIMIT={int(ram_limit)}")
    cmd += [*objs, "-Wl,--start-group", "-lc", "-lm", "-lgcc", "-Wl,--end-group", "-o", elf]
    commands.append(" ".join(map(str, cmd)))
    _run(cmd)
    return map_file


def build_harness(lib_dir, prefix: str, target: str, out_dir, *, stack_size: int | None = None,
                  ram_limit: int | None = None, library_cflags=()) -> Build:
    """Compile an exported library with the harness for a target; returns the linked build.

    Parameters
    ----------
    lib_dir : path
        The folder ``bankc export`` wrote (``PREFIX.h``, ``PREFIX.c``, ...).
    prefix : str
        The export's prefix.
    target : {"m7", "m4"}
    out_dir : path
        Where objects, ``harness.elf`` and ``harness.map`` go (created).
    stack_size : int, optional
        Bytes of stack at the top of RAM (sections.ld's default: 64 KiB).
    ram_limit : int, optional
        Bytes of RAM to use from the board's 4 MiB (a smaller part's RAM): .data, .bss, heap
        and stack must fit in it (the link fails when the static part does not, the
        library's init when its heap does not).
    library_cflags : sequence of str
        Extra flags for the library's two files only (experiments, e.g. README.md's
        ``-fsingle-precision-constant``).

    Raises
    ------
    ToolchainMissing, BuildError
    """
    tools = find_tools()
    tgt = TARGETS[target]
    lib = Path(lib_dir).resolve()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    precision = library_precision(lib, prefix)
    commands: list = []
    roles = {f"{prefix}.o": "step", f"{prefix}_data.o": "bank data"}
    objs = [_compile(tools, tgt, lib / (Path(name).stem + ".c"), out / name,
                     [f"-I{lib}", *library_cflags], commands)
            for name in roles]
    harness = [_compile(tools, tgt, HERE / src, out / (Path(src).stem + ".o"), HARNESS_CFLAGS, commands)
               for src in HARNESS_SOURCES]
    harness.append(_compile(tools, tgt, HERE / "harness.c", out / "harness.o",
                            [*HARNESS_CFLAGS, f"-DBKC_PREFIX={prefix}", f"-I{lib}"], commands))
    elf = out / "harness.elf"
    map_file = _link(tools, tgt, [*objs, *harness], elf, commands, stack_size, ram_limit)
    return Build(elf=elf, map_file=map_file, lib_dir=lib, target=tgt, prefix=prefix, precision=precision,
                 library_objects=roles, harness_objects=tuple(p.name for p in harness),
                 commands=commands)


def build_calibration(target: str, out_dir) -> Path:
    """Compile ``calibrate.c`` for a target; returns its ELF."""
    tools = find_tools()
    tgt = TARGETS[target]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    commands: list = []
    objs = [_compile(tools, tgt, HERE / src, out / (Path(src).stem + ".o"), HARNESS_CFLAGS, commands)
            for src in ("calibrate.c", *HARNESS_SOURCES)]
    elf = out / "calibrate.elf"
    _link(tools, tgt, objs, elf, commands, None)
    return elf


# ---- footprint --------------------------------------------------------------------------------

#: Output sections by what they occupy: flash holds the first four and .data's initializers.
FLASH_SECTIONS = (".isr_vector", ".text", ".rodata", ".ARM.exidx")
RAM_SECTIONS = (".data", ".bss")
_OUTPUT = re.compile(r"^(\.[\w.]+)\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)")
_INPUT = re.compile(r"^ (\S+)?\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s*(.*)$")
_INPUT_NAME = re.compile(r"^ (\.\S+|COMMON)$")


def _map_entries(map_file: Path):
    """(output section, input section, bytes, object) of every input section in the map.

    The bytes are those the entry adds to its output section: clipped to the section's
    extent and to what earlier entries did not cover (merged string sections are listed at
    their pre-merge size over bytes that already belong to another object).
    """
    lines = Path(map_file).read_text(encoding="utf-8").splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("Linker script and memory map"))
    out, end, cursor, pending = None, 0, 0, None
    for i, ln in enumerate(lines[start + 1:], start + 1):
        if ln.startswith("."):
            head = ln if len(ln.split()) > 1 else ln + " " + lines[i + 1].strip()
            m = _OUTPUT.match(head)
            out = ln.split()[0]
            cursor = int(m.group(2), 16) if m else 0
            end = cursor + (int(m.group(3), 16) if m else 0)
            pending = None
            continue
        if ln.startswith(" *fill*"):
            name, obj = "*fill*", "*fill*"
            m = _INPUT.match(ln.replace("*fill*", "", 1))
        else:
            m = _INPUT_NAME.match(ln)
            if m:
                pending = m.group(1)
                continue
            m = _INPUT.match(ln)
            if m is None or ln.startswith(" *(") or not (m.group(1) or pending) or not m.group(4):
                pending = None
                continue
            name, obj = m.group(1) or pending, m.group(4).strip()
            pending = None
        if m is None:
            continue
        addr, size = int(m.group(2), 16), int(m.group(3), 16)
        lo, hi = max(addr, cursor), min(addr + size, end)
        if hi > lo:
            cursor = hi
            yield out, name, hi - lo, obj


def _role(obj: str, name: str, build: Build) -> str:
    base = Path(obj.split("(")[0]).name
    if base in build.library_objects:
        return build.library_objects[base]
    if base in build.harness_objects:
        return "workspace" if name in (".bss.ws", ".data.ws") else "harness"
    if obj == "*fill*":
        return "padding"
    return "libc/libm/libgcc"


ROLES = ("step", "bank data", "workspace", "harness", "libc/libm/libgcc", "padding")


def footprint(build: Build) -> dict:
    """Bytes of flash and static RAM by role and section kind, from the linker map.

    Returns
    -------
    dict
        ``by_role``: role -> ``{"text", "rodata", "data", "bss", "flash", "ram"}`` (bytes;
        ``text`` includes the vector table and .ARM.exidx); ``flash`` and ``ram`` totals
        (``ram`` static only: .data + .bss; heap and stack are measured by the run);
        ``library_flash`` / ``library_ram`` (step + bank data, + the workspace for
        RAM); ``size``: arm-none-eabi-size's text, data, bss, which the totals equal;
        ``soft_double``: the libgcc soft-float double routines linked (a single-precision
        FPU runs double arithmetic through them).
    """
    tools = find_tools()
    by_role = {r: dict(text=0, rodata=0, data=0, bss=0) for r in ROLES}
    for out, name, size, obj in _map_entries(build.map_file):
        if out in FLASH_SECTIONS:
            kind = "rodata" if out == ".rodata" else "text"
        elif out in RAM_SECTIONS:
            kind = out[1:]
        else:
            continue
        by_role[_role(obj, name, build)][kind] += size
    for r in by_role.values():
        r["flash"] = r["text"] + r["rodata"] + r["data"]
        r["ram"] = r["data"] + r["bss"]
    fields = _run([tools["size"], "-B", build.elf]).stdout.splitlines()[1].split()
    size = dict(text=int(fields[0]), data=int(fields[1]), bss=int(fields[2]))
    total = {k: sum(r[k] for r in by_role.values()) for k in ("text", "rodata", "data", "bss")}
    if (total["text"] + total["rodata"], total["data"], total["bss"]) != (size["text"], size["data"], size["bss"]):
        raise BuildError(f"{build.map_file}: the map's sections {total} do not add up to "
                         f"arm-none-eabi-size's {size}")
    lib = ("step", "bank data")
    nm = _run([tools["nm"], build.elf]).stdout.split()
    soft = sorted({s for s in nm if re.fullmatch(r"__aeabi_(d\w+|[fi]2d|l2d|ul2d|ui2d)|__\w+df[23]", s)})
    return dict(by_role=by_role, flash=sum(r["flash"] for r in by_role.values()),
                ram=sum(r["ram"] for r in by_role.values()),
                library_flash=sum(by_role[r]["flash"] for r in lib),
                library_ram=sum(by_role[r]["ram"] for r in (*lib, "workspace")), size=size,
                soft_double=soft)
