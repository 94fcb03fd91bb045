# MICA-like REALISTIC scenario, the default of `spin-att simulate`, `make demo` and `make bench`
# (spin_att_nodes.sim.scenario). The physical sections are the flight team's nominal values; the
# truth of a run is drawn from them and the `knowledge` sigmas with the run's seed
# (spin_att_nodes.sim.world), and the `errors` blocks add what a real flight has and the
# estimators do not model. mica_ideal.yaml is the same flight in the estimators' own world.
#
# MICA (Magnetosphere-Ionosphere Coupling in the Alfven Resonator) flew from Poker Flat
# Research Range, Alaska, in February 2012. No GPS broadcast navigation file of that day is
# shipped with the project, so the epoch is a real date for which one is: 2022-01-01
# (brdc0010.22n, see ../ephemeris/README.md), at a time of day when 11 GPS satellites are
# more than 15 deg above the Poker Flat horizon. The trajectory, spin and sensors are modelled
# on the paper's description of the MICA sub-payload (Chiang & Psiaki, ION GNSS 2012).
# The physical sections hold the flight team's nominal values. Every value carries its unit in its name; all keys are required, unknown keys are errors.
name: mica_realistic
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
  bias_sigma_t: 2.0e-7                     # hard iron, 200 nT per axis, constant (knowledge 1-sigma)
hci:
  sensor_id: 0
  boresight_body: [0.9659, 0.0, -0.2588]   # 15 deg below the spin plane: crosses the limb twice a turn
  horizon_altitude_m: 40000.0              # infrared horizon (CO2 layer)
  timing_sigma_s: 0.001
multipath:
  enabled: false
  relative_amplitude: 0.2
  excess_delay_m: 10.0
knowledge:                                 # 1-sigma of the team's pre-flight knowledge of the nominal values above
  inertia_sigma_fraction: 0.03             # per principal moment: a pre-flight mass-properties measurement, 3 %
  principal_axis_misalignment_sigma_deg: 0.3   # per axis: products of inertia unknown (booms, harness)
  spin_rate_sigma_hz: 0.01                 # despin/spin-up system tolerance
  antenna_position_sigma_m: 0.001          # surveyed antenna reference points, per axis
  noise_level_sigma_log: 0.3               # every noise level (oscillator, magnetometer, HCI) within ~x1.35 of its data sheet
  mag_scale_sigma: 0.005                   # fluxgate pre-flight calibration (0.5 %)
  mag_nonorthogonality_sigma_deg: 0.1
  mag_misalignment_sigma_deg: 0.3          # sensor to body alignment after integration
  mag_soft_iron_sigma: 0.005               # per element, relative
  mag_time_tag_sigma_s: 0.003              # telemetry frame time tag against GPS time
  hci_boresight_sigma_deg: 0.3
  hci_horizon_altitude_sigma_m: 3000.0     # mean CO2-layer horizon of the flight against 40 km
  hci_timing_bias_sigma_s: 0.002           # detector / electronics delay
  field_model_sigma_t: 3.5e-7              # field beyond IGRF: sqrt(external^2 + crustal^2) of errors.external_field
  phase_pattern_sigma_m: 0.004             # single-difference budget: differential PCV (~1.5 mm at 45 deg off boresight, see
                                           # errors.phase_centre) and vehicle multipath (reflection 0.3 x gain toward the
                                           # reflection, ~ -6 dB: 0.15 lambda / 2 pi = 4.5 mm per antenna where a reflector is seen)
  fixed: {}                                # drawn value -> fixed truth (names: spin_att_nodes.sim.world.DRAWN)
errors:                                    # what a real flight has and the estimators do not model
  phase_centre:
    enabled: true
    source: "magnitudes typical of published L1 calibrations of patch antennas (IGS/NGS ANTEX entries: PCO up 40-70 mm, PCV within -10..+5 mm down to 10 deg elevation, individual calibrations differing by a few mm at low elevation); the pattern is parametric (sim/pattern.py), not a copy of one calibration"
    antex_file: ""                          # empty: the parametric model; or an ANTEX 1.4 file with antenna_types
    antenna_types: []
    pco_up_m: 0.055
    pco_horizontal_sigma_m: 0.001
    pcv_low_elevation_m: -0.008
    unit_to_unit_sigma_m: 0.003
  vehicle_multipath:
    enabled: true
    source: "specular reflection from body-fixed metal surfaces (image method); coefficient 0.3 for a conductor seen by an RHCP patch (handedness reversal, ~10 dB cross-polar rejection); geometry of a MICA-like forward deck with an instrument mast and a boom root fitting"
    reflection_coefficient: 0.3
    reflectors:
      - point_body_m: [0.0, 0.0, 0.38]     # payload deck, 2 cm below the antennas
        normal_body: [0.0, 0.0, 1.0]
        radius_m: 0.25
      - point_body_m: [0.0, 0.20, 0.55]    # instrument mast plate beside the antennas
        normal_body: [0.0, -1.0, 0.0]
        radius_m: 0.15
      - point_body_m: [-0.28, 0.0, 0.50]   # boom root fitting, closer to antenna B
        normal_body: [1.0, 0.0, 0.0]
        radius_m: 0.10
  rf_chains:
    enabled: true
    source: "front-end band-pass of a 2-bit L1 C/A receiver (2-4 MHz two-sided); ns-level chain-to-chain group delay; line bias drifting a few hundredths of a cycle in ten minutes with temperature"
    bandwidth_hz: 2.5e6
    filter_order: 4
    differential_group_delay_s: 3.0e-9
    line_bias_drift_m_s: 1.0e-5            # 0.03 cycle in 570 s
  magnetometer:
    enabled: true                          # scale, non-orthogonality, misalignment, soft iron, time tag: drawn from knowledge
    source: "fluxgate calibration tolerances (knowledge.mag_*)"
  external_field:
    enabled: true
    source: "external (magnetospheric / auroral electrojet) field of a few hundred nT in an active aurora, as MICA flew into; crustal and current-structure field smooth along the path"
    external_sigma_t: 3.0e-7
    crustal_sigma_t: 1.5e-7
    correlation_length_m: 1.0e5
  hci:
    enabled: true
    source: "CO2-layer infrared horizon altitude varying with season, latitude and the tangent point (40 +- 5 km)"
    horizon_variation_m: 5000.0
  oscillator_flicker:
    enabled: true
    source: "OCXO flicker floor: Allan deviation 1e-11 (h_-1 = 1e-22 / (2 ln 2))"
    h_minus1: 7.2e-23
