"""Independent reference kinematics for tests: eq. 2 of the thesis, one pose at a time.

Written from the thesis' general form of the DH matrix and Figure 6, with no
use of surfid's kinematics code.
"""

from __future__ import annotations

import math

import numpy as np


def dh_matrix(a, alpha, d, theta):
    ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
    return np.array([
        [ct, -st * ca, st * sa, a * ct],
        [st, ct * ca, -ct * sa, a * st],
        [0.0, sa, ca, d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def irb2000_flange(q):
    """Figure 6 of the thesis (mm -> m), theta2 = q2 - pi/2, theta3 = q3 - q2."""
    q1, q2, q3, q4, q5, q6 = q
    rows = [
        (0.0, -math.pi / 2, 0.750, q1),
        (0.710, 0.0, 0.0, q2 - math.pi / 2),
        (0.125, -math.pi / 2, 0.0, q3 - q2),
        (0.0, math.pi / 2, 0.850, q4),
        (0.0, -math.pi / 2, 0.0, q5),
        (0.0, 0.0, 0.100, q6),
    ]
    t = np.eye(4)
    for row in rows:
        t = t @ dh_matrix(*row)
    return t


def irb2000_sensor(q, offset=(0.0, 0.0, 0.0)):
    """Flange rotated by pi/4 about z6 (Figure 6, row S with tool length 0)."""
    s = dh_matrix(0.0, 0.0, 0.0, math.pi / 4)
    s[:3, 3] = offset
    return irb2000_flange(q) @ s
