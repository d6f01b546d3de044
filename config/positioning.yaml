# Default configuration of the positioning-with-heading experiment (sections 4-5 of the paper).
# Every key of led_ros.config.RunConfig may appear here (the world section takes the keys of
# led_ros.tasks.positioning.world.PositioningConfig); `led-ros train` writes the resolved configuration.
task: positioning
iterations: 500          # the paper's budget
hidden: 6                # a 32-6-2 network: 212 parameters, lambda = 20
xnes:
  eta_cov: authors-code  # 0.5 * min(0.25, 1/p) = 0.0024
demonstration:
  learning_rate: 0.2
ed:
  demonstration: online    # the learner drives while w accumulates (online was D's better mode here)
  special: extra
  special_rank: always-second
  # sequential: a copy of ind trained as D trains (the most literal reading), chosen by the rule fixed
  # before the study's results (docs/results/study/STUDY.md: 1 of the 5 claims, against 0 for trial-mean)
  accumulation: sequential
  learning_rate: 0.2
selection:
  candidates: 10
  trials: 99               # 11 trials of each of the 9 area pairs
world:
  trials_per_evaluation: 9
  trial_steps: 1000        # 50 s
  # dP = min(1, offset / 5 cm): chosen by the calibration against the paper's demonstrator score
  # (docs/results/calibration/CALIBRATION.md: 0.800 over 500 random trials against its 0.79)
  position_norm: fixed
  position_scale: 0.05
