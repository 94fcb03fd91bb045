# MICA-like IDEAL scenario (spin_att_nodes.sim.scenario): the world the estimators assume. The
# truth equals the nominal values (every knowledge sigma 0) and no error source is on: for
# verifying the algorithms against the Cramér-Rao bound. The default world is mica_realistic.yaml.
#
# MICA (Magnetosphere-Ionosphere Coupling in the Alfven Resonator) flew from Poker Flat
# Research Range, Alaska, in February 2012. No GPS broadcast navigation file of that day is
# shipped with the project, so the epoch is a real date for which one is: 2022-01-01
# (brdc0010.22n, see ../ephemeris/README.md), at a time of day when 11 GPS satellites are
# more than 15 deg above the Poker Flat horizon. The trajectory, spin and sensors are modelled
# on the paper's description of the MICA sub-payload (Chiang & Psiaki, ION GNSS 2012).
# The physical sections hold the flight team's nominal values. Every value carries its unit in its name; all keys are required, unknown keys are errors.
name: mica_ideal
seed: 20120219
epoch:
  launch_gps_time: "2022-01-01T00:56:40"   # GPS time scale (no leap seconds)
  ephemeris_file: brdc0010.22n             # bare name: spin_att_nodes/data/ephemeris/
window:
  start_after_launch_s: 200.0              # after boom deployment (booms out at ~168 s)
  duration_s: 60.0
launch:                                    # Poker Flat Research Range
  latitude_deg: 65.12
  longitude_deg: -147.48
  height_m: 200.0
  azimuth_deg: 0.0                         # northward, over the range
  elevation_deg: 85.0
  burn_time_s: 40.0
  thrust_acceleration_m_s2: 67.0           # gives an apogee of 325 km, impact 557 s after launch
rigid_body:
  principal_inertia_kg_m2: [5.2, 5.0, 1.1] # z is the minor axis
  spin_rate_hz: 0.3
  initial_coning_deg: 3.0
  spin_axis_azimuth_deg: 200.0             # angular momentum direction, launch-site ENU, at window start
  spin_axis_elevation_deg: 80.0
  initial_spin_phase_deg: 0.0
  dissipation_enabled: true
  dissipation_coefficient_kg_m2_s: 0.01    # coning grows from 3.0 to about 4.6 deg in 60 s
antennas:
  ids: [A, B]
  positions_body_m:                        # baseline b_AB = r_A - r_B = 0.3 m along body x
    - [0.15, 0.0, 0.40]
    - [-0.15, 0.0, 0.40]
  boresight_body: [0.0, 0.0, 1.0]          # both along the spin axis
  gain_rolloff_db_at_90_deg: 10.0
  blockage_cutoff_deg: 85.0
  line_bias_m: 0.0437                      # antenna A's RF chain phase offset (0.2296 cycle)
front_end:
  sample_rate_hz: 5.714e6
  if_frequency_hz: 1.405e6
  center_frequency_hz: 1575.42e6
  encoding: real                           # real | complex
  bits_per_sample: 2
  agc_threshold_sigma: 1.0
  cn0_boresight_dbhz: 45.0
receiver_clock:                            # common to both antennas (TCXO-like)
  bias_s: 1.2e-6
  drift_s_s: 2.0e-8                        # 31.5 Hz of apparent Doppler
  bias_noise_psd_s2_s: 1.0e-22             # h0 / 2, h0 = 2e-22: 5e-4 cycle of L1 phase per ms (OCXO-like)
  drift_noise_psd_s2_s3: 4.0e-22           # 2 pi^2 h-2, h-2 = 2e-23: the drift wanders 0.2 Hz in 60 s
bursts:
  mode: burst                              # burst | continuous (continuous: duration = period)
  duration_s: 0.0228
  period_s: 0.5
truth:
  grid_step_s: 0.001
  attitude_rate_hz: 50.0
secondary_receiver:
  rate_hz: 1.0
  position_sigma_m: 3.0
  velocity_sigma_m_s: 0.05
  clock_bias_s: -3.5e-7                    # its own clock, not the RF front end's
  clock_drift_s_s: 1.5e-9
magnetometer:
  rate_hz: 100.0
  noise_sigma_t: 5.0e-8                    # 50 nT
  bias_sigma_t: 2.0e-7                     # 200 nT per axis, constant
hci:
  sensor_id: 0
  boresight_body: [0.9659, 0.0, -0.2588]   # 15 deg below the spin plane: crosses the limb twice a turn
  horizon_altitude_m: 40000.0              # infrared horizon (CO2 layer)
  timing_sigma_s: 0.001
multipath:
  enabled: false
  relative_amplitude: 0.2
  excess_delay_m: 10.0
knowledge:                                 # 1-sigma of the team's knowledge: all 0, the truth is the nominal world
  inertia_sigma_fraction: 0.0
  principal_axis_misalignment_sigma_deg: 0.0
  spin_rate_sigma_hz: 0.0
  antenna_position_sigma_m: 0.0
  noise_level_sigma_log: 0.0
  mag_scale_sigma: 0.0
  mag_nonorthogonality_sigma_deg: 0.0
  mag_misalignment_sigma_deg: 0.0
  mag_soft_iron_sigma: 0.0
  mag_time_tag_sigma_s: 0.0
  hci_boresight_sigma_deg: 0.0
  hci_horizon_altitude_sigma_m: 0.0
  hci_timing_bias_sigma_s: 0.0
  field_model_sigma_t: 0.0
  phase_pattern_sigma_m: 0.0
errors:                                    # every error source off (see mica_realistic.yaml for their values)
  phase_centre:
    enabled: false
    source: "off"
    antex_file: ""
    antenna_types: []
    pco_up_m: 0.0
    pco_horizontal_sigma_m: 0.0
    pcv_low_elevation_m: 0.0
    unit_to_unit_sigma_m: 0.0
  vehicle_multipath:
    enabled: false
    source: "off"
    reflection_coefficient: 0.0
    reflectors: []
  rf_chains:
    enabled: false
    source: "off"
    bandwidth_hz: 2.5e6
    filter_order: 4
    differential_group_delay_s: 0.0
    line_bias_drift_m_s: 0.0
  magnetometer:
    enabled: false
    source: "off"
  external_field:
    enabled: false
    source: "off"
    external_sigma_t: 0.0
    crustal_sigma_t: 0.0
    correlation_length_m: 1.0e5
  hci:
    enabled: false
    source: "off"
    horizon_variation_m: 0.0
  oscillator_flicker:
    enabled: false
    source: "off"
    h_minus1: 0.0
