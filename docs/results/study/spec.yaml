# The study committed beside it (STUDY.md): the calibrated task's campaign, 10 replications, under
# the readings issue 27 asked for first, beside the default (`sequential`).  Run into the campaign's
# directory, it trains only the readings' own runs:
#   led-ros study docs/results/study/spec.yaml --out runs/reproduce
# config/study.yaml is the whole grid (the readings of S_d and the d-then-e baseline as well).
replications: 10
tasks: [exploration, positioning]
conditions: [e, d-offline, d-online, ed]
readings:
  - label: sequential         # the shipped defaults
    set: {ed.accumulation: sequential}
  - label: eta-cov-paper      # the printed rate, 0.5 max(0.25, 1/lambda) = 0.125, not the authors' code's
    set: {xnes.eta_cov: paper, ed.accumulation: sequential}
    tasks: [exploration]
    conditions: [e, ed]
  # Positioning's E&D under the printed rate diverges (its first seed's covariance overflowed at
  # iteration 47 and the search produced NaN parameters; docs/results/README.md), so the reading is
  # run for E alone there.
  - label: eta-cov-paper-e
    set: {xnes.eta_cov: paper, ed.accumulation: sequential}
    tasks: [positioning]
    conditions: [e]
  - label: position-initial   # dP over the starting distance, the reading before the calibration
    set: {world.position_norm: initial}
    tasks: [positioning]
    conditions: [e, d-online, ed]
  - label: noise              # 5 % uniform sensor and motor noise in the calibrated task
    set: {world.sensor_noise: 0.05, world.motor_noise: 0.05}
    tasks: [positioning]
    conditions: [e, ed]
  - label: cma                # CMA-ES from pycma as the search of E and E&D, the rest as the defaults
    set: {optimizer: cma, ed.accumulation: sequential}
    conditions: [e, ed]
