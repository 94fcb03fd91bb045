# Parameters of the spin_att graph (ROS format; the same file feeds --params-file and
# `spin-att process --params`). Each node has its own section; values in SI units.

tracker:
  ros__parameters:
    accumulation_interval_s: 0.001              # coherent accumulation interval, s (a multiple of 1 ms)
    bank_subblocks: 4                           # sub-blocks per interval (Doppler dimension of the bank)
    bank_code_offsets: 4                        # code offsets in the correlator bank (even: none at the predicted peak)
    bank_code_spacing_chips: 0.36               # code offset spacing of the bank, chips
    lma_iterations: 1                           # discriminator iterations per interval (1 = one Gauss-Newton step from the prediction)
    tracking_passes: 2                          # filter/smoother passes for a newly acquired signal, each re-linearising the discriminator at the smoothed states
    predicted_tracking_passes: 1                # the same for a signal predicted from the previous burst (its bank centre is already close)
    acquisition_doppler_step_hz: 250.0          # FFT acquisition Doppler bin, Hz (divides 1 kHz)
    acquisition_max_ms: 20                      # FFT acquisition: 1 ms blocks summed non-coherently
    acquisition_false_alarm_probability: 0.001  # FFT acquisition: probability that noise alone passes, per PRN search
    reacquisition_interval_s: 2.0              # a PRN not tracked is searched again after this long, s (0 = every burst)
    unaided_doppler_halfwidth_hz: 10000.0       # unaided Doppler search half-width, Hz
    detection_cn0_dbhz: 30.0                    # estimated C/N0 below which a track is WEAK, dB-Hz
    min_valid_fraction: 0.5                     # intervals whose discriminator converged, below = FAILED
    clock_phase_psd_cycles2_s: 0.00025         # clock white-frequency noise, carrier cycles^2/s (h0/2 f_L1^2; default: the scenario's OCXO, h0 = 2e-22)
    clock_freq_psd_hz2_s: 0.001                 # clock random-walk frequency noise, Hz^2/s (2 pi^2 h-2 f_L1^2; default: h-2 = 2e-23)
    jerk_psd_hz2_s3: 30.0                       # Doppler-rate random walk (line-of-sight jerk), Hz^2/s^3
    code_psd_chips2_s: 1e-06                    # code-minus-carrier random walk, chips^2/s
    amplitude_psd_1_s: 10.0                     # amplitude random walk, (normalised amplitude)^2/s
    bit_residual_threshold: 1.0                 # data-bit test: residual-norm difference to flip, Eq. (7)
    aiding: true                                # use ephemeris + receiver state to aid acquisition and bit edges
    elevation_mask_deg: 0.0                     # aided PRN selection: elevation above the Earth's limb seen from the receiver, deg
    clock_drift_sigma_s_s: 1e-06                # a-priori front-end clock drift 1-sigma, s/s
    aided_doppler_sigma_hz: 3.0                 # geometric Doppler prediction 1-sigma (antenna motion, velocity error), Hz
    doppler_rate_sigma_hz_s: 5.0                # Doppler-rate prior 1-sigma about the aided prediction, Hz/s
    unaided_doppler_rate_sigma_hz_s: 20.0       # Doppler-rate prior 1-sigma without aiding, Hz/s
    acquisition_doppler_sigma_hz: 60.0          # Doppler prior 1-sigma after FFT acquisition, Hz
    acquisition_code_sigma_chips: 0.25          # code-phase prior 1-sigma after FFT acquisition, chips
    saturation_fraction: 0.9                    # an antenna with more samples than this at full scale is BAD_INPUT
    receiver_state_max_gap_s: 10.0              # aided: a burst farther than this outside two or more receiver states is BAD_INPUT, s
    worker_threads: 0                           # threads for the independent per-signal work (banks and filters, acquisition, noise); 0 = $SPIN_ATT_WORKER_THREADS or 1 (2 threads were slower on 2 cores); same output for any count

diff_phase:
  ros__parameters:
    antenna_a: A
    antenna_b: B
    baseline_body_m: [0.3, 0.0, 0.0]     # nominal (surveyed) r_A - r_B of the default scenario (mica_realistic.yaml); the true one differs by ~1 mm
    eci_epoch_gps_s: -1.0                # < 0: the first burst's stamp (the bag start)

attitude:
  ros__parameters:
    inertia_kg_m2: [5.2, 5.0, 1.1]       # nominal mass properties of mica_realistic (the true ones differ: knowledge 3 %, axes 0.3 deg)
    spin_period_s: 3.3333333333333335    # nominal spin 0.3 Hz
    spin_axis_body: [0.0, 0.0, 1.0]
    batch_length_s: 6.0
    batch_period_s: 4.0
    epoch_offset_s: -1.0                 # batch epoch t0 after the window start; < 0: the window middle
    arc_reduction: mean                  # smoothed samples in a burst are ~fully correlated: one per arc, their mean
    sample_correlation_time_s: 0.004     # arc_reduction gls only
    min_satellites: 4
    min_arcs: 12
    seed: 0
    screen_starts: 2048
    screen_refine_steps: 3
    chunk: 8
    max_restarts: 64
    max_iterations: 40
    start_reject_norm: 1.0
    chi2_probability: 0.999
    seed_from_previous: false
    max_step_s: 0.1
    output_rate_hz: 20.0
    end_tolerance_s: 0.5
    # model-error terms from the default scenario's knowledge section (mica_realistic.yaml), not tuned against truth:
    phase_model_sigma_m: 0.004           # knowledge.phase_pattern_sigma_m: antenna patterns + vehicle multipath
    inertia_sigma_fraction: 0.03         # knowledge.inertia_sigma_fraction
    principal_axis_sigma_deg: 0.3        # knowledge.principal_axis_misalignment_sigma_deg
    baseline_sigma_m: 0.002              # sqrt(2 (antenna_position_sigma_m^2 + errors.phase_centre.pco_horizontal_sigma_m^2)): both antennas

mag_hci:
  ros__parameters:
    inertia_kg_m2: [5.2, 5.0, 1.1]
    spin_period_s: 3.3333333333333335
    spin_axis_body: [0.0, 0.0, 1.0]
    batch_length_s: 6.0                  # same windows as the GPS batch; epoch = window middle
    batch_period_s: 4.0
    seed: 0
    screen_starts: 512
    lm_starts: 3
    field_rotation_starts: 36
    max_iterations: 40
    chi2_probability: 0.999
    max_step_s: 0.1
    output_rate_hz: 20.0
    mag_noise_sigma_t: 5.0e-8            # the default scenario's magnetometer white noise
    mag_bias_sigma_t: 2.0e-7             # its constant bias (estimated per batch with this prior)
    mag_model_sigma_t: 5.0e-8            # per 0.1 s bin: unmodelled boom dissipation over a batch
    mag_bin_s: 0.1
    min_mag_bins: 10
    hci_horizon_altitude_m: 40000.0
    hci_min_rate_rad_s: 0.05
    min_crossings: 2
    outlier_sigma: 5.0
    position_margin_s: 2.0
    eci_epoch_gps_s: -1.0                # < 0: the first receiver state (the bag start)
    # consider terms from the default scenario's knowledge section (mica_realistic.yaml), not tuned against truth:
    inertia_sigma_fraction: 0.03         # knowledge.inertia_sigma_fraction
    principal_axis_sigma_deg: 0.3        # knowledge.principal_axis_misalignment_sigma_deg
    field_model_sigma_t: 3.5e-7          # knowledge.field_model_sigma_t
    mag_scale_sigma: 0.005               # knowledge.mag_scale_sigma
    mag_nonorthogonality_sigma_deg: 0.1  # knowledge.mag_nonorthogonality_sigma_deg
    mag_misalignment_sigma_deg: 0.3      # knowledge.mag_misalignment_sigma_deg
    mag_soft_iron_sigma: 0.005           # knowledge.mag_soft_iron_sigma
    mag_time_tag_sigma_s: 0.003          # knowledge.mag_time_tag_sigma_s
    hci_boresight_sigma_deg: 0.3         # knowledge.hci_boresight_sigma_deg
    hci_horizon_sigma_m: 3000.0          # knowledge.hci_horizon_altitude_sigma_m: the flight's mean horizon
    hci_horizon_variation_sigma_m: 3536.0  # errors.hci.horizon_variation_m / sqrt(2): each of a, b in a cos(az) + b sin(az)
    hci_timing_bias_sigma_s: 0.002       # knowledge.hci_timing_bias_sigma_s

attitude_joint:                          # the joint GPS + magnetometer + HCI batch (issue 7)
  ros__parameters:                       # GPS batch parameters: the attitude node's defaults unless set here
    mag_noise_sigma_t: 5.0e-8            # the magnetometer / HCI models, as for mag_hci
    mag_bias_sigma_t: 2.0e-7
    mag_model_sigma_t: 5.0e-8            # as for mag_hci: both batch epochs are the window middle
    mag_bin_s: 0.1
    min_mag_bins: 10
    hci_horizon_altitude_m: 40000.0
    hci_min_rate_rad_s: 0.05
    min_crossings: 2
    outlier_sigma: 5.0
    position_margin_s: 2.0
    eci_epoch_gps_s: -1.0                # < 0: the phases' eci epoch
    inertia_kg_m2: [5.2, 5.0, 1.1]       # nominal, as for attitude
    spin_period_s: 3.3333333333333335
    # consider terms, as for attitude and mag_hci (the knowledge section of mica_realistic.yaml):
    phase_model_sigma_m: 0.004
    baseline_sigma_m: 0.002
    inertia_sigma_fraction: 0.03
    principal_axis_sigma_deg: 0.3
    field_model_sigma_t: 3.5e-7
    mag_scale_sigma: 0.005
    mag_nonorthogonality_sigma_deg: 0.1
    mag_misalignment_sigma_deg: 0.3
    mag_soft_iron_sigma: 0.005
    mag_time_tag_sigma_s: 0.003
    hci_boresight_sigma_deg: 0.3
    hci_horizon_sigma_m: 3000.0
    hci_horizon_variation_sigma_m: 3536.0
    hci_timing_bias_sigma_s: 0.002

attitude_smoother:                       # the flight-long smoother (issue 13): one solution over every single difference
  ros__parameters:
    inertia_kg_m2: [5.2, 5.0, 1.1]       # nominal, as for attitude; the ratios and axes are estimated from the prior below
    inertia_sigma_fraction: 0.03         # knowledge.inertia_sigma_fraction: prior of each principal moment
    principal_axis_sigma_deg: 0.3        # knowledge.principal_axis_misalignment_sigma_deg: prior per axis
    dissipation_coefficient_kg_m2_s: 0.01  # nominal boom dissipation (rigid_body section), modelled in the propagation
    dissipation_sigma_fraction: 0.0      # the knowledge gives no 1-sigma for it
    baseline_sigma_m: 0.002              # as for attitude: antenna survey and horizontal phase-centre offsets, both antennas
    extra_acceleration_psd_rad2_s3: 0.0
    line_bias_rw_psd_m2_s: 5.0e-8
    pattern_degree: 12                   # differential phase pattern: real harmonics of degrees 2..12, the whole prior spectrum
    pattern_top_degree: 12               # top of the prior spectrum: 2 k h for surfaces up to h ~ 0.18 m from the antennas
    pattern_sigma_m: 0.004               # knowledge.phase_pattern_sigma_m: prior RMS of the pattern, equal power per degree 2..12
    phase_model_sigma_m: 0.004           # knowledge.phase_pattern_sigma_m: white model error per arc, as for attitude
    knot_spacing_s: 2.0
    node_spacing_s: 0.05
    max_step_s: 0.1
    max_iterations: 30
    max_outlier_rounds: 4
    outlier_probability: 0.999
    chi2_probability: 0.999
    covariance_chunk_knots: 64
    arc_reduction: mean                  # as for attitude
    sample_correlation_time_s: 0.004
    output_rate_hz: 20.0
    lag_s: 0.0                           # 0: the whole flight at the end of the input; > 0: segments of this length
    lag_overlap_s: 10.0
