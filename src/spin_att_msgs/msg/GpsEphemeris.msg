# GPS L1 C/A broadcast ephemeris (IS-GPS-200 subframes 1-3), one per PRN per issue of data.
# header.stamp: GPS time of the time of ephemeris (toe).
std_msgs/Header header
uint8 prn
uint16 week                 # full GPS week number of toe (not modulo 1024)
float64 toe_s               # time of ephemeris, s of GPS week
float64 toc_s               # time of clock, s of GPS week
float64 af0_s               # clock bias, s
float64 af1_s_s             # clock drift, s/s
float64 af2_s_s2            # clock drift rate, s/s^2
float64 tgd_s               # group delay L1-L2, s
uint16 iode
uint16 iodc
uint8 health                # 0 = healthy
float64 ura_m               # user range accuracy, m
float64 fit_interval_h      # fit interval, h
float64 sqrt_a_sqrt_m       # square root of semi-major axis, m^0.5
float64 eccentricity
float64 i0_rad
float64 omega0_rad          # longitude of ascending node at weekly epoch, rad
float64 omega_rad           # argument of perigee, rad
float64 m0_rad              # mean anomaly at toe, rad
float64 delta_n_rad_s       # mean motion difference, rad/s
float64 idot_rad_s          # inclination rate, rad/s
float64 omega_dot_rad_s     # rate of right ascension, rad/s
float64 cuc_rad
float64 cus_rad
float64 crc_m
float64 crs_m
float64 cic_rad
float64 cis_rad
