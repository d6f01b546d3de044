# Default configuration of the obstacle-avoidance task (Floreano & Mondada 1994; not in the paper):
# the exploration arena, robot and budgets (docs/choices.md, "Avoidance world"). These are the
# defaults of RunConfig, written out so that the task ships a config as the paper's tasks do.
# Every key of led_ros.config.RunConfig may appear here; omitted keys take their defaults, and
# `led-ros train` writes the fully resolved configuration to <out>/config.yaml.
# Command-line flags (--task, --condition, --seed, --iterations, --threads) override this file.
task: avoidance
iterations: 500          # the paper's budget; D gets 500 x 25 x 1500 = 1.875e7 steps of backprop
hidden: 6                # a 6-6-2 network: 56 parameters, lambda = 16
xnes:
  eta_cov: authors-code  # 0.5 * min(0.25, 1/p); "paper" is the printed 0.5 * max(0.25, 1/lambda)
  eta_ind: 1.0
  initial_candidates: 100
demonstration:
  learning_rate: 0.2
ed:
  demonstration: offline   # the demonstrator drives while w accumulates (as for exploration)
  special: extra           # S_d is a 17th sample beside lambda = 16
  special_rank: always-second
  # sequential: a copy of ind trained as D trains (the most literal reading), chosen by the rule fixed
  # before the study's results (docs/results/study/STUDY.md: 1 of the 5 claims, against 0 for trial-mean)
  accumulation: sequential
selection:
  candidates: 10
  trials: 100
world:
  trials_per_evaluation: 25
  trial_steps: 1500
  sensor_noise: 0.0
  motor_noise: 0.0
