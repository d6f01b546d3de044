# The study of issue 9: the paper's campaign under each reading of its open choices
# (docs/choices.md quotes the sentence each reads).  Run it with
#   led-ros study config/study.yaml --out runs/study --jobs 1
# Readings apply their `set` overrides on top of config/<task>.yaml; a run two readings share
# (E and D never read ed.*) is run once, so every reading names every condition and only
# the runs its overrides change are trained for it.  Results: docs/results/study/STUDY.md.
replications: 10
tasks: [exploration, positioning]
conditions: [e, d-offline, d-online, ed, d-then-e]
# Every reading pins what it reads, so the grid means the same whatever the shipped default is.
# The grid ran with `trial-mean` as the shipped default; by the rule below `sequential` became it,
# and has 20 replications (the first 10 are the grid's).
readings:
  - label: sequential         # reading 1: a copy of ind trained pattern by pattern, as D trains
    set: {ed.accumulation: sequential}
    replications: 20
  - label: sequential-batch   # reading 2: each trial's mean change applied before the next trial
    set: {ed.accumulation: sequential-batch}
  - label: trial-mean         # the earlier default: w sums each trial's mean change computed at ind
    set: {ed.accumulation: trial-mean}
  - label: baseline           # reading 3: equation 4 minus 1/lambda (changes E as well as E&D)
    set: {xnes.utility: baseline, ed.accumulation: trial-mean}
  - label: position-fixed     # sensitivity: the fixed 1.5 m position scale instead of the initial distance
    set: {world.position_norm: fixed}
    tasks: [positioning]
    conditions: [e]
  - label: noise              # sensitivity: 5 % uniform sensor and motor noise
    set: {world.sensor_noise: 0.05, world.motor_noise: 0.05}
    tasks: [positioning]
    conditions: [e]
# The rule for the default, fixed before the results were seen (docs/choices.md): the readings of
# S_d the text allows, most literal first.  The one reproducing the most of the paper's five claims
# across both tasks wins; ties go to more of the claims' tests holding, then to the more literal.
# xnes.utility stays `paper` (the printed equation has no offset) and the sensitivity readings are
# never defaults.
choose_default: [sequential, sequential-batch, trial-mean]
