# Single-differenced carrier phase between two antennas for one burst and one PRN, Eq. (9):
#   single_diff_range_m = lambda * (phi_A - phi_B) = los_eci^T A^T(q) baseline_body_m + delta_rho0 + lambda*dn + w
# header.stamp: GPS time of the burst's first sample. header.frame_id: "eci".
std_msgs/Header header
uint32 burst_index
uint8 prn
string antenna_a
string antenna_b
float64[3] baseline_body_m            # b_AB = r_A - r_B in frame "body", m
uint32 arc_id                         # a new arc (new integer ambiguity) per burst and PRN
float64 eci_epoch_gps_s               # GPS time at which "eci" coincides with WGS-84 ECEF, s
float64 wavelength_m
float64[] t_rel_s                     # sample times relative to header.stamp, s
float64[] single_diff_range_m         # lambda * (phi_A - phi_B), m
float64[] sigma_m                     # 1-sigma of single_diff_range_m, m
float64[3] los_eci                    # unit line of sight rocket -> satellite in "eci" at mid-burst
bool half_cycle_corrected             # true when a data-bit mismatch between A and B was repaired
string status_reason                  # empty when clean
