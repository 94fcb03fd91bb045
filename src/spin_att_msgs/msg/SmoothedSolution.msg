# The flight-long attitude smoother's solution (issue 13, attitude/smoother.py): the knots of one
# multiple-shooting solve with their covariance, the global parameters with theirs, and quality.
# header.stamp: ROS time of the first knot. header.frame_id: "eci".
# The stream /attitude/smoothed/quaternion and angular_velocity published from this solution covers
# [header.stamp + stream_start_rel_s, header.stamp + stream_end_rel_s).
std_msgs/Header header
float64 eci_epoch_gps_s               # GPS time at which "eci" coincides with WGS-84 ECEF, s
float64 stream_start_rel_s            # first published stream stamp relative to header.stamp, s
float64 stream_end_rel_s              # end (exclusive) of the published stream, relative to header.stamp, s
# knots (N): state at each knot
float64[] knot_rel_s                  # knot times relative to header.stamp, s
geometry_msgs/Quaternion[] knot_q     # orientation of "body" in "eci" at each knot, ROS (x, y, z, w) order
geometry_msgs/Vector3[] knot_omega_body_rad_s  # body rate w.r.t. eci, in "body", rad/s
float64[] knot_covariance             # N row-major 6x6 of (dtheta_body rad (3), domega_body rad/s (3))
float64[] line_bias_m                 # line bias at each knot, m
float64[] line_bias_sigma_m           # its 1-sigma, m
# global parameters (G): inertia ratios, principal-axis misalignment, baseline error, phase pattern,
# line bias and drift
string[] global_names
float64[] global_values
float64[] global_covariance           # row-major GxG (0 rows/columns for parameters held at their prior)
float64[9] inertia_kg_m2              # estimated tensor, row-major (nominal J_zz scale: only ratios are observable)
float64[9] nominal_inertia_kg_m2      # the prior tensor the dynamics globals are relative to
uint8 pattern_degree                  # L: real spherical harmonics of degrees 2..L (attitude/pattern.py)
float64[] pattern_coefficients_m      # their coefficients, m (pattern.harmonic_names order)
# what the stream's covariance needs (attitude/smoother.py: sample)
string[] dynamics_estimated           # names of the D estimated dynamics globals
float64[] knot_dynamics_cross_covariance  # N row-major 6xD: each knot's (dtheta, domega) with them
float64 acceleration_psd_rad2_s3      # process noise: white angular acceleration per body axis
float64 dissipation_coefficient_kg_m2_s  # the nominal boom dissipation modelled in the propagation
float64 knot_spacing_s
float64 node_spacing_s
float64 max_step_s
# integers (one per arc, absolute) and their quality given the state
uint8[] arc_prns
uint32[] arc_ids
int32[] integer_ambiguities
float64[] arc_ratio                   # LAMBDA ratio (second best / best) of each arc's ILS
float64[] arc_success_rate            # bootstrapped success rate of each arc's integer
bool[] arc_excluded                   # the arc failed the chi-square test and was left out
float64[] arc_residual_m                # fixed residual z - prediction - lambda n, m
float64 min_ratio                     # over the arcs used
float64 success_rate                  # product of the used arcs' success rates
uint32 excluded_arcs
# solve
uint32 num_measurements
uint32 num_satellites
float64 cost                          # whitened sum of squares (measurements, defects, priors)
uint32 dof
float64 chi2_threshold                # chi-square quantile of the cost at chi2_probability
uint32 iterations                     # Levenberg-Marquardt iterations, all rounds
bool converged
string status_reason                  # why not converged, empty otherwise
