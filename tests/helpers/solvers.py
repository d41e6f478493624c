"""Fault-injecting wrappers of the real QP solvers (the runtime's ``daqp.Model`` and Clarabel
solver): the next solves report the given exit codes. Used by ``tests/test_runtime_faults.py``
and the closed-loop campaigns ``tests/stress/faults.py`` and ``tests/stress/export_equality.py``."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np


class FlakyDaqp:
    """Delegates to the real daqp.Model; the next solves report the given exit flags, and each
    injected failure also wrecks the real workspace (an indefinite H), so a runtime that did not
    start the next solve from a clean workspace would go on failing or solve the wrong QP."""

    def __init__(self, real, flags):
        self.real, self.flags = real, list(flags)

    def setup(self, *a, **kw):
        return self.real.setup(*a, **kw)

    def update(self, **kw):
        return self.real.update(**kw)

    @property
    def settings(self):
        return self.real.settings

    @settings.setter
    def settings(self, value):
        self.real.settings = value

    def solve(self):
        x, fval, flag, info = self.real.solve()
        if self.flags:
            flag = self.flags.pop(0)
            self.real.update(H=-np.eye(x.size))
            x = np.full_like(x, np.nan)
        return x, fval, flag, info


class FlakyBankc:
    """Delegates to bankc's real :class:`~bankc.runtime.activeset.ActiveSetQP`; the next solves
    report the given exit flags, and each injected failure also plants a wrong "last active
    set" (every simple bound at its upper side), so a runtime that did not forget it after a
    failure would start the next solve from garbage."""

    def __init__(self, real, flags):
        self.real, self.flags = real, list(flags)

    def __getattr__(self, name):
        return getattr(self.real, name)

    def solve(self, U_free, lower, upper):
        U, flag, it = self.real.solve(U_free, lower, upper)
        if self.flags:
            flag = self.flags.pop(0)
            n = self.real.n
            self.real._act[:n] = np.arange(n)
            self.real._sides[:n] = 1.0
            self.real.n_last = n
            U = np.full_like(U, np.nan)
        return U, flag, it


class FlakyClarabel:
    def __init__(self, real, names):
        self.real, self.names = real, list(names)

    def update(self, **kw):
        return self.real.update(**kw)

    def solve(self):
        sol = self.real.solve()
        if self.names:
            return SimpleNamespace(status=self.names.pop(0), x=[math.nan] * 15, iterations=7)
        return sol
