"""Stage 2: the envelope grid of operating points over roll and pitch.

Roll lives on (-pi, pi]; a roll range spanning the full circle is periodic, and its
grid is ``-180 + 360 (k + 1) / n`` degrees, k = 0..n-1 (no duplicate at +-180).
Pitch lies within +-89 deg: the config stage refuses operating points closer to +-90 deg,
where H(eta) of eq. 2 is singular (``config_checks.OPERATING_PITCH_MAX_DEG``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bankc.compile.config import EnvelopeConfig

__all__ = ["Envelope", "make_envelope"]


@dataclass(frozen=True)
class Envelope:
    """Operating points of the bank.

    Attributes
    ----------
    operating_points : ndarray, shape (M, 2)
        [roll0, pitch0] in rad. For a grid, roll-major: index = i_roll * n_pitch + i_pitch.
    kind : str
        ``"grid"`` or ``"list"``.
    roll_values : ndarray, shape (n_roll,)
        Grid roll values in rad (empty for a list).
    pitch_values : ndarray, shape (n_pitch,)
        Grid pitch values in rad (empty for a list).
    roll_periodic : bool
        The roll grid covers the full circle and wraps.
    """

    operating_points: np.ndarray
    kind: str
    roll_values: np.ndarray
    pitch_values: np.ndarray
    roll_periodic: bool

    def __len__(self) -> int:
        return self.operating_points.shape[0]


def make_envelope(cfg: EnvelopeConfig) -> Envelope:
    """Grid (or list) the operating points of an envelope config.

    Parameters
    ----------
    cfg : EnvelopeConfig
        Ranges in degrees (the grid itself: :meth:`EnvelopeConfig.axes_deg`).

    Returns
    -------
    Envelope
        Angles in rad.
    """
    pts = np.deg2rad(cfg.operating_points_deg())
    if cfg.points_deg is not None:
        return Envelope(pts, "list", np.empty(0), np.empty(0), False)
    roll, pitch = cfg.axes_deg()
    return Envelope(pts, "grid", np.deg2rad(roll), np.deg2rad(pitch), cfg.roll_periodic)
