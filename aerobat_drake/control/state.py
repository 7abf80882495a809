"""The state Y and input Ω of the collocation controller's prediction model F(Y, Ω, φ) (paper Section IV,
eqs. 3 and 5), and the regulators' nominal lengths and strokes in the order of L.

State (17), SI units, angles in radians:

    Y = [L (6), L̇ (6), roll, pitch, ω_B (3)]

L are the six regulator lengths in the order [left L3b, L5a, L5b, right L3b, L5a, L5b] (metres), L̇ their
rates (m/s), roll and pitch are Drake's RollPitchYaw angles of R_WB (R_WB = Rz(yaw)·Ry(pitch)·Rx(roll); with
B x forward, y left, z up, positive pitch is nose down, so the paper's −10° pitch is nose up), and ω_B is
the body's angular velocity in W expressed in B (rad/s). Yaw does not enter the roll/pitch kinematics or
the moment map, so it is not carried. The input Ω (6) are the commanded regulator lengths (metres).
"""

import numpy as np

from aerobat_drake.robot.kinematics import NOMINAL_REGULATOR_LENGTHS, REGULATOR_STROKES

NUM_REGULATORS = 6
NUM_STATES = 17

LENGTHS = slice(0, 6)
RATES = slice(6, 12)
ROLL = 12
PITCH = 13
OMEGA = slice(14, 17)
STATE_NAMES = tuple(
    [f"{side}_{name}" for side in ("left", "right") for name in ("l3b", "l5a", "l5b")]
    + [f"{side}_{name}_rate" for side in ("left", "right") for name in ("l3b", "l5a", "l5b")]
    + ["roll", "pitch", "wx_B", "wy_B", "wz_B"]
)

LENGTHS_NOMINAL = np.concatenate([NOMINAL_REGULATOR_LENGTHS, NOMINAL_REGULATOR_LENGTHS])
"""Nominal regulator lengths, metres, in the order of L."""
LENGTHS_MIN = np.array([s.minimum for s in REGULATOR_STROKES] * 2)
"""Lower stroke limits, metres, in the order of L."""
LENGTHS_MAX = np.array([s.maximum for s in REGULATOR_STROKES] * 2)
"""Upper stroke limits, metres, in the order of L."""
