"""bankc.runtime: the flight side. Imports numpy and h5py only (DAQP or Clarabel when chosen
as the QP backend, cryptography when a signed bank or ``load_bank(path, trust=...)`` checks a
signature).

The chain, one module per stage::

    read.py        bank.h5 -> Bank                 load_bank: format, version, layout,
                                                   checksums, digest; read-only arrays
      hdf5.py        hostile structure refused before any data is read
      bank.py        the Bank type; checks.py: what its content must mean, size caps
      trust.py       ed25519 signatures: a broken one refused always, trust= the signers
      ed25519.py     degenerate (small-order, off-subgroup) public keys refused
    selector.py    (roll, pitch) -> controller     nearest operating point, O(1) on a grid,
                                                   optional hysteresis, envelope flag
    softswitch.py  switch -> stage weights         alpha/beta schedule of section III-D,
                                                   overlapping switches folded
    qp.py          QP workspace per controller     bankc's dual active set (activeset.py,
                                                   the C export's too), DAQP or Clarabel;
                                                   one table per backend onto Status
    controller.py  MMPC.step(x, x_ref, thrust) -> StepResult (torque, controller, status)

A flight loop::

    from bankc.runtime import MMPC, load_bank
    ctl = MMPC(load_bank("bank.h5"))
    while flying:
        res = ctl.step(x, x_ref, T)   # x: [roll, pitch, yaw, p, q, r]; x_ref: [roll, pitch, yaw]; T: N
        apply_torque(res.u)           # N*m, always finite and inside the bank's bounds
"""

from bankc.errors import Status
from bankc.runtime.bank import Bank
from bankc.runtime.controller import LMPC, MMPC, StepResult, hover_controller
from bankc.runtime.qp import ACTIVESET_STATUS, CLARABEL_STATUS, DAQP_STATUS
from bankc.runtime.read import BankVersionWarning, load_bank
from bankc.runtime.softswitch import alpha_schedule

__all__ = [
    "ACTIVESET_STATUS",
    "Bank",
    "BankVersionWarning",
    "CLARABEL_STATUS",
    "DAQP_STATUS",
    "LMPC",
    "MMPC",
    "Status",
    "StepResult",
    "alpha_schedule",
    "hover_controller",
    "load_bank",
]
