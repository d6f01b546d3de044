# The calibration of the positioning task (issue 27; the rule: led_ros/reproduce/calibration.py).
# The paper measures its task once: "the average performance of the demonstrator robot calculated
# over 500 trials is 0.79".  Each dimension below is a detail the text leaves open that changes what
# the demonstrator scores; its readings are world values of config/positioning.yaml, in the order
# that breaks ties (docs/choices.md quotes the sentence each reads).  `literal` names the reading of
# the text's own words (or of FARSA's defaults where the text is silent); a dimension without one
# has no literal reading, so none of its readings counts as a departure.
#   led-ros calibrate config/calibration.yaml --out runs/calibration
task: positioning
target: 0.79
target_rounding: 0.005   # printed to two decimals
trials: 500
seed: 1000               # the held-out random trials the reports' "500 random" score uses
bootstrap: 2000
dimensions:
  - name: dP normalisation      # "the position offset normalized in the range [0.0, 1.0]": no scale given
    readings:
      - {label: initial distance, set: {position_norm: initial}}
      - {label: 5 cm, set: {position_norm: fixed, position_scale: 0.05}}
      - {label: 29 cm, set: {position_norm: fixed, position_scale: 0.29}}   # twice robot + red radius
      - {label: 1.5 m, set: {position_norm: fixed, position_scale: 1.5}}    # about the starting distance
      - {label: arena side, set: {position_norm: arena}}
  - name: theta sign            # "theta is positive ... on the right": the printed formulas then turn away
    literal: right-positive
    readings:
      - {label: left-positive, set: {demonstrator_theta: left-positive}}
      - {label: right-positive, set: {demonstrator_theta: right-positive}}
  - name: destination side      # alpha, "the relative angle between the red and the blue cylinder"
    literal: toward blue        # the same words give the target heading, red -> blue
    readings:
      - {label: away from blue, set: {demonstrator_side: away-from-blue}}
      - {label: toward blue, set: {demonstrator_side: toward-blue}}
  - name: frame of alpha        # "the coordinates of the destination point over planar surface"
    literal: world
    readings:
      - {label: world, set: {demonstrator_alpha_frame: world}}
      - {label: robot, set: {demonstrator_alpha_frame: robot}}
  - name: line l                # "the straight line (l) connecting red and blue cylinders"
    literal: line
    readings:
      - {label: line, set: {demonstrator_line: line}}
      - {label: segment, set: {demonstrator_line: segment}}
  - name: v_min                 # the printed formulas' v_min; the motors span [-27, 27] cm/s
    literal: -27 cm/s
    readings:
      - {label: -27 cm/s, set: {demonstrator_vmin: -0.27}}
      - {label: 0 cm/s, set: {demonstrator_vmin: 0.0}}
  - name: motor noise           # the text names none; FARSA's motors add none unless configured
    literal: none
    readings:
      - {label: none, set: {motor_noise: 0.0}}
      - {label: 5 %, set: {motor_noise: 0.05}}
