# The study of issue 27: the paper's campaign under each reading of its open choices, in the
# calibrated positioning task (docs/choices.md quotes the sentence each reads).  Run it into the
# campaign's directory, so that the runs it shares with `led-ros reproduce` are not trained again:
#   led-ros study config/study.yaml --out runs/reproduce --jobs 1
# Readings apply their `set` overrides on top of config/<task>.yaml; a run two readings share
# (E and D never read ed.*) is run once.  Results: docs/results/study/STUDY.md.
replications: 10
tasks: [exploration, positioning]
conditions: [e, d-offline, d-online, ed, d-then-e]
# Every reading pins what it reads, so the grid means the same whatever the shipped default is.
readings:
  - label: sequential         # the shipped default: a copy of ind trained pattern by pattern, as D trains
    set: {ed.accumulation: sequential}
  - label: sequential-batch   # each trial's mean change applied before the next trial
    set: {ed.accumulation: sequential-batch}
  - label: trial-mean         # w sums each trial's mean change computed at ind
    set: {ed.accumulation: trial-mean}
  - label: baseline           # equation 4 minus 1/lambda (changes E as well as E&D)
    set: {xnes.utility: baseline, ed.accumulation: sequential}
  - label: eta-cov-paper      # the printed rate, 0.5 max(0.25, 1/lambda) = 0.125, not the authors' code's
    set: {xnes.eta_cov: paper, ed.accumulation: sequential}
    conditions: [e, ed]
  - label: position-initial   # positioning with dP over the starting distance, the reading before the calibration
    set: {world.position_norm: initial}
    tasks: [positioning]
    conditions: [e, d-online, ed]
  - label: noise              # 5 % uniform sensor and motor noise in the calibrated task
    set: {world.sensor_noise: 0.05, world.motor_noise: 0.05}
    tasks: [positioning]
    conditions: [e, ed]
# The rule that chose `sequential` before the first study's results (docs/choices.md): the readings
# of S_d the text allows, most literal first; the one reproducing the most claims wins, ties to more
# tests holding, then to the more literal.  STUDY.md applies it again to these runs.
choose_default: [sequential, sequential-batch, trial-mean]
