# What duty cycle gives what accuracy: burst length 0.0114 / 0.0228 / 0.0456 s every 0.5 s
# (duty cycle 2.28 / 4.56 / 9.12 %), 5 seeds each, 30 s flights of the default scenario.
#   spin-att campaign campaigns/duty_cycle.yaml --out out/campaigns/duty_cycle --workers 2
#   spin-att campaign-report out/campaigns/duty_cycle
name: duty_cycle
scenario: mica_ideal                   # a shipped scenario (spin_att_nodes/data/scenarios/), or a YAML path
params: null                           # the shipped config/params.yaml
seeds: 5                               # seeds 1..5 (the same five for every variant)
steps: [simulate, process, score]
set:
  window.duration_s: 30.0
  bursts.period_s: 0.5
grid:
  duty_cycle_percent:                  # a named axis: what the report plots against
    values: [2.28, 4.56, 9.12]
    set:
      bursts.duration_s: [0.0114, 0.0228, 0.0456]
