"""Flight stage 3: the soft-switching schedules: section III-D's, and blended first moves.

The paper (after Wang et al. 2005): a switch from controller 1 to controller 2 that
starts at step ``k_s`` blends, for the next N steps, the parameters of every stage
``i`` of the horizon::

    theta_{1->2}(i) = alpha_k(i) theta_1 + beta_k(i) theta_2,     beta_k(i) = 1 - alpha_k(i)

    alpha_k(i) = lambda^(k - k_s + i)   if k + i < N + k_s     (i = 0 .. N-1)
               = 0                      otherwise
    alpha_k(N) = alpha_k(N-1)                                    (terminal stage, P)

``theta`` is (P, Q, R) in the paper ("weights" mode). bankc's "models" mode blends the
prediction model (A, B) of every stage with the same schedule as well; in the paper's
own configuration every controller has the same P, Q, R, so only that mode changes the
torque. Note ``lambda^0 = 1`` for every lambda, also 0: at ``k = k_s`` stage 0 still
carries controller 1's parameters (its R on u(k_s) and, in "models" mode, its model
for x(k_s+1)); with ``lambda = 0`` every later stage, and every stage after ``k_s``,
is controller 2's: the abrupt switch of the paper.

Overlapping switches (a new switch at ``k_s'`` before the previous one finished): the
"previous controller" of the new switch is the blend that was in use, which keeps
evolving on its own schedule::

    w_k(i) = alpha'_k(i) w_k^old(i) + beta'_k(i) e_3

where ``w`` is the vector of controller weights of stage i (convex: non-negative,
summing to 1) and ``w^old`` is what the older switch(es) would give at step k. So at
``k_s'`` stage 0 is exactly the old blend's stage 0 (``alpha'(0) = 1``): nothing jumps,
and every older switch is gone at the latest N steps after the newest one started.

**Blended first moves** (mode "moves", :class:`FirstMoveSwitch`): a switch from controller 1
to 2 at ``k_s`` solves both controllers' own QPs at every step of the switch, with the same
state, reference and rotor limits, and applies::

    u(k) = alpha_k(0) u_1(k) + beta_k(0) u_2(k),   alpha_k(0) = lambda^(k - k_s),   k - k_s < N

the first stage of the paper's schedule. Both moves lie in the torque set, which is convex,
so their blend does too; neither QP is re-condensed or refactorized, so a switch step costs
two steady steps at most. A switch that starts while another is in progress blends from the
controller that was the target (the older source drops out): at most two QPs per step. The
paper's mode "weights" blends only the weights: when every controller has the same Q and R
and its own (DARE) P, its blended QP differs from the target's only in the terminal weight of
the first switch step, by lambda^(N-1), and is the target's own QP after that, so the torque
jumps at a controller change as with an abrupt switch.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from bankc.format import LAM_RANGE

__all__ = ["alpha_schedule", "SoftSwitch", "FirstMoveSwitch"]


def alpha_schedule(k: int, k_s: int, horizon: int, lam: float) -> np.ndarray:
    """alpha_k(i) for i = 0..N of a switch that started at step k_s (section III-D).

    Parameters
    ----------
    k : int
        Current step, ``k >= k_s``.
    k_s : int
        Step at which the switch started.
    horizon : int
        Prediction horizon N >= 1.
    lam : float
        Soft-switching lambda in [0, 1]; 0 is an abrupt switch.

    Returns
    -------
    ndarray, shape (N + 1,)
        alpha_k(0..N), with ``alpha_k(N) = alpha_k(N-1)``. ``beta = 1 - alpha``.
    """
    if k < k_s:
        raise ValueError(f"alpha_schedule: k = {k} precedes the switch start k_s = {k_s}")
    if horizon < 1:
        raise ValueError(f"alpha_schedule: horizon must be >= 1, got {horizon}")
    if not LAM_RANGE[0] <= lam <= LAM_RANGE[1]:
        raise ValueError(f"alpha_schedule: lambda must lie in [0, 1], got {lam}")
    N = int(horizon)
    alpha = np.zeros(N + 1)
    for i in range(N):
        if k + i < N + k_s:
            alpha[i] = float(lam) ** (k - k_s + i)  # 0.0 ** 0 == 1.0
    alpha[N] = alpha[N - 1]
    return alpha


class SoftSwitch:
    """Which controllers weigh how much at each stage of the horizon, step by step.

    Call :meth:`update` once per control step with the controller the selector chose.
    While a switch is in progress, :attr:`weights` holds the stage weights.

    Parameters
    ----------
    n_controllers : int
        Mr.
    horizon : int
        N.
    lam : float
        lambda in [0, 1].

    Attributes
    ----------
    weights : ndarray, shape (N + 1, Mr)
        ``weights[i, c]``: weight of controller c at stage i (rows convex). Valid after
        :meth:`update` returned True; row N is the terminal stage (P).
    alpha_table : ndarray, shape (N, N + 1)
        ``alpha_table[s] = alpha_schedule(k_s + s, k_s, N, lam)``, s = k - k_s.
    """

    def __init__(self, n_controllers: int, horizon: int, lam: float):
        N = int(horizon)
        self.horizon = N
        self.lam = float(lam)
        Mr = int(n_controllers)
        self.alpha_table = np.array([alpha_schedule(s, 0, N, lam) for s in range(N)])
        # diag(alpha): the fold w <- alpha w is a matrix product (a broadcast would allocate)
        self._alpha_diag = np.array([np.diag(row) for row in self.alpha_table])  # (N, N+1, N+1)
        self._beta_table = 1.0 - self.alpha_table  # (N, N+1)
        # a switch s steps old still blends iff some alpha is non-zero (monotone in s)
        self._alive = [bool(row.any()) for row in self.alpha_table]
        self.weights = np.zeros((N + 1, Mr))
        self._spare = np.zeros((N + 1, Mr))
        self._cols = ([self.weights[:, c] for c in range(Mr)], [self._spare[:, c] for c in range(Mr)])
        self._switches: deque = deque()  # (k_s, target), oldest first
        self._base = -1  # controller before the oldest switch still in progress
        self._current = -1  # target of the newest switch (the active controller)
        self.compute_weights = True  # False: only track the schedule (the caller needs no weights)

    def reset(self) -> None:
        """Forget every switch; the next :meth:`update` starts without blending."""
        self._switches.clear()
        self._base = -1
        self._current = -1

    @property
    def active(self) -> int:
        """Controller the selector chose last (-1 before the first update)."""
        return self._current

    @property
    def n_switches(self) -> int:
        """Switches still blending (overlapping ones count one each)."""
        return len(self._switches)

    def update(self, k: int, target: int) -> bool:
        """Advance to step k with the controller ``target`` selected.

        Parameters
        ----------
        k : int
            Step index; increases by one per control step.
        target : int
            Controller chosen by the selector at step k.

        Returns
        -------
        bool
            True when a switch is in progress; then :attr:`weights` is valid.
        """
        if self._current < 0:
            self._base = self._current = target
        elif target != self._current:
            self._switches.append((k, target))
            self._current = target
        sw = self._switches
        if not sw:
            return False
        # drop finished switches: once the newest dead one is found, it and all older collapse
        N = self.horizon
        dead = -1
        for j in range(len(sw) - 1, -1, -1):
            s = k - sw[j][0]
            if s >= N or not self._alive[s]:
                dead = j
                break
        if dead >= 0:
            self._base = sw[dead][1]
            for _ in range(dead + 1):
                sw.popleft()
            if not sw:
                return False
        if not self.compute_weights:
            return True
        cols = self._cols
        if len(sw) == 1:  # one switch: w = alpha e_base + beta e_c
            k_s, c = sw[0]
            self.weights.fill(0.0)
            np.copyto(cols[0][self._base], self.alpha_table[k - k_s])
            np.copyto(cols[0][c], self._beta_table[k - k_s])
            return True
        bufs = (self.weights, self._spare)
        cur = 0
        bufs[0].fill(0.0)
        cols[0][self._base].fill(1.0)
        for k_s, c in sw:
            s = k - k_s
            np.dot(self._alpha_diag[s], bufs[cur], out=bufs[1 - cur])  # w <- alpha w + beta e_c
            cur = 1 - cur
            col = cols[cur][c]
            np.add(col, self._beta_table[s], out=col)
        if cur:
            np.copyto(self.weights, self._spare)
        return True


class FirstMoveSwitch:
    """The schedule of mode "moves": which two controllers blend their first moves, by how much.

    Call :meth:`update` once per control step with the controller the selector chose; while
    it returns True, ``u = alpha u_source + (1 - alpha) u_target`` (module docstring).

    Parameters
    ----------
    horizon : int
        N: a switch lasts at most N steps.
    lam : float
        lambda in [0, 1].

    Attributes
    ----------
    source : int
        Controller switched from (valid while a switch is in progress).
    alpha : float
        Its weight lambda^(k - k_s).
    alphas : tuple of float
        ``alphas[s] = lambda^s`` for s = 0..N-1 (0.0 ** 0 == 1).
    """

    def __init__(self, horizon: int, lam: float):
        N = int(horizon)
        self.horizon = N
        self.lam = float(lam)
        self.alphas = tuple(self.lam ** s for s in range(N))
        self.source = -1
        self.alpha = 0.0
        self._current = -1
        self._start = 0
        self._on = False

    def reset(self) -> None:
        """Forget every switch."""
        self.source = self._current = -1
        self._on = False

    @property
    def active(self) -> int:
        """Controller the selector chose last (-1 before the first update)."""
        return self._current

    @property
    def n_switches(self) -> int:
        """1 while a switch is in progress, else 0."""
        return int(self._on)

    def update(self, k: int, target: int) -> bool:
        """Advance to step k with ``target`` selected; True while a switch is in progress."""
        if self._current < 0:
            self._current = target
        elif target != self._current:
            self.source, self._current, self._start, self._on = self._current, target, k, True
        if not self._on:
            return False
        s = k - self._start
        if s >= self.horizon or self.alphas[s] == 0.0:
            self._on = False
            return False
        self.alpha = self.alphas[s]
        return True
