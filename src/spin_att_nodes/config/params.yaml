# Parameters of the spin_att graph (ROS format; the same file feeds --params-file and
# `spin-att process --params`). Each node has its own section; values in SI units.

diff_phase:
  ros__parameters:
    antenna_a: A
    antenna_b: B
    baseline_body_m: [0.3, 0.0, 0.0]     # r_A - r_B of the default scenario (mica_default.yaml)
    eci_epoch_gps_s: -1.0                # < 0: the first burst's stamp (the bag start)

attitude:
  ros__parameters:
    inertia_kg_m2: [5.2, 5.0, 1.1]       # known mass properties of the default scenario
    spin_period_s: 3.3333333333333335    # nominal spin 0.3 Hz
    spin_axis_body: [0.0, 0.0, 1.0]
    batch_length_s: 6.0
    batch_period_s: 4.0
    samples_per_arc: 1                   # smoothed samples in a burst are not independent
    min_satellites: 4
    min_arcs: 12
    seed: 0
    screen_starts: 2048
    chunk: 8
    max_restarts: 64
    max_iterations: 40
    start_reject_norm: 1.0
    chi2_probability: 0.999
    seed_from_previous: false
    max_step_s: 0.1
    output_rate_hz: 20.0
    end_tolerance_s: 0.5
