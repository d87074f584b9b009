"""SI unit constants and converters used at the boundaries.

Inside surfid everything is SI (m, rad, s, N, N·m, kg). People see mm and
degrees; lab files carry motor radians and N·dm. Multiply a value in a unit by
the constant to get SI (``5 * MM`` is 0.005 m), divide SI by it to display.
"""

import math

MM = 1e-3  #: one millimetre [m]
DEG = math.pi / 180.0  #: one degree [rad]
N_DM = 0.1  #: one newton-decimetre [N·m]
N_MM = 1e-3  #: one newton-millimetre [N·m]
N_PER_MM = 1e3  #: one newton per millimetre [N/m]
STANDARD_GRAVITY = 9.80665  #: [m/s²]; cells set their own g in the robot file

TORQUE_UNITS = {"N*m": 1.0, "N*dm": N_DM, "N*mm": N_MM}
"""Raw torque units a sensor may report, with their factor to N·m."""
