"""Unit conversions used at the edges (files, CLI, report).

Everything inside the package is SI with angles in radians. These factors are
applied once, where a value enters or leaves the program.
"""

from __future__ import annotations

import math

__all__ = ["DEG", "GRAVITY", "G_CM2", "MH", "MNM", "RPM", "RPM_PER_V"]

#: One degree in radians.
DEG = math.pi / 180.0
#: One millihenry in henry.
MH = 1e-3
#: One gram square centimetre in kg m^2.
G_CM2 = 1e-7
#: One millinewton metre in N m.
MNM = 1e-3
#: One revolution per minute in rad/s.
RPM = 2.0 * math.pi / 60.0
#: A speed constant of one rpm/V in rad/s per volt.
RPM_PER_V = RPM
#: Standard gravity, m/s^2. The paper's Table 4 appears to use 9.81 (0.03 % more).
GRAVITY = 9.80665
