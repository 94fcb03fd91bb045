"""Physical and GPS constants (IS-GPS-200, WGS-84). SI units throughout."""

C_M_S = 299_792_458.0
"""Speed of light, m/s."""
F_L1_HZ = 1575.42e6
"""GPS L1 carrier frequency, Hz."""
LAMBDA_L1_M = C_M_S / F_L1_HZ
"""GPS L1 carrier wavelength, m (about 0.1903 m)."""
CA_CHIP_RATE_HZ = 1.023e6
"""C/A code chipping rate, chips/s."""
CA_CODE_LENGTH = 1023
"""C/A code period, chips."""
CA_CODE_PERIOD_S = CA_CODE_LENGTH / CA_CHIP_RATE_HZ
"""C/A code period, s (1 ms)."""
NAV_BIT_PERIOD_S = 0.020
"""Navigation data bit period, s (50 bit/s)."""
CODE_CARRIER_RATIO = CA_CHIP_RATE_HZ / F_L1_HZ
"""Code-to-carrier frequency ratio (1/1540)."""
MU_EARTH_M3_S2 = 3.986005e14
"""WGS-84 Earth gravitational parameter used by IS-GPS-200, m^3/s^2."""
OMEGA_EARTH_RAD_S = 7.2921151467e-5
"""WGS-84 Earth rotation rate, rad/s."""
F_REL_S_SQRT_M = -4.442807633e-10
"""Relativistic clock correction constant F of IS-GPS-200, s/m^0.5."""
WGS84_A_M = 6_378_137.0
"""WGS-84 semi-major axis, m."""
WGS84_F = 1.0 / 298.257223563
"""WGS-84 flattening."""
SECONDS_PER_WEEK = 604_800.0
"""Seconds in a GPS week."""
