# Navigation solution of the secondary GPS receiver (gives the positions used for lines of sight).
# header.stamp: GPS time of the solution. header.frame_id: "ecef" (WGS-84).
std_msgs/Header header
float64[3] position_ecef_m
float64[3] velocity_ecef_m_s
float64 clock_bias_s                  # receiver clock bias, s
float64 clock_drift_s_s               # receiver clock drift, s/s
float64[9] position_covariance_m2     # row-major 3x3, ECEF
float64[9] velocity_covariance_m2_s2  # row-major 3x3, ECEF
