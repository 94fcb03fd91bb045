# One attitude batch solution (Section IV): state at the batch epoch t0 plus its quality.
# header.stamp: GPS time of the batch epoch t0. header.frame_id: "eci".
std_msgs/Header header
float64 eci_epoch_gps_s               # GPS time at which "eci" coincides with WGS-84 ECEF, s
float64 window_start_rel_s            # window start relative to header.stamp, s
float64 window_end_rel_s              # window end relative to header.stamp, s
geometry_msgs/Quaternion q0           # orientation of "body" in "eci" at t0, ROS (x, y, z, w) order
geometry_msgs/Vector3 omega0_body_rad_s  # angular velocity of body w.r.t. eci, in "body", rad/s
float64[36] covariance                # row-major 6x6 of (dtheta_body rad (3), domega_body rad/s (3))
float64 delta_rho0_m                  # common-mode differential range bias, m
uint8[] arc_prns                      # one entry per arc in the batch
uint32[] arc_ids
int32[] integer_ambiguities           # dn per arc relative to the reference arc, cycles
uint8 reference_prn
float64 cost                          # final weighted least-squares cost
uint32 iterations                     # LM iterations of the accepted start
uint32 restarts                       # random starts tried
float64 ratio                         # LAMBDA ratio test (second best / best)
float64 success_rate                  # bootstrapped success rate
uint32 num_measurements
uint32 num_satellites
bool converged
string status_reason                  # why not converged, empty otherwise
