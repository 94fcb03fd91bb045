# What antenna baseline gives what accuracy: 0.15 / 0.3 / 0.6 m along body x, 5 seeds each,
# 30 s flights of the default scenario. The estimator is told each run's baseline (a design
# value the flight team knows), through diff_phase.baseline_body_m.
#   spin-att campaign campaigns/baseline.yaml --out out/campaigns/baseline --workers 2
#   spin-att campaign-report out/campaigns/baseline
name: baseline
scenario: mica_ideal
params: null
seeds: 5
steps: [simulate, process, score]
set:
  window.duration_s: 30.0
grid:
  baseline_m:                          # antennas at +-b/2 on body x, 0.40 m up the spin axis
    values: [0.15, 0.3, 0.6]
    set:
      antennas.positions_body_m:
        - [[0.075, 0.0, 0.40], [-0.075, 0.0, 0.40]]
        - [[0.15, 0.0, 0.40], [-0.15, 0.0, 0.40]]
        - [[0.3, 0.0, 0.40], [-0.3, 0.0, 0.40]]
      diff_phase.baseline_body_m:
        - [0.15, 0.0, 0.0]
        - [0.3, 0.0, 0.0]
        - [0.6, 0.0, 0.0]
