"""benchmarks.mcu: the exported C library on QEMU's Cortex-M7 and Cortex-M4F boards.

    harness.c + startup.c + semihost.c + calib.c   bare-metal harness (C, README.md)
    toolchain.py   targets, cross build, footprint from the linker map
    qemu.py        trace files, QEMU runs, calibration, the benchmark CLI
"""
