# Experiment 3 of Zeidan et al. (SAB 2014): AMOS II hexapod, five targets, four boxes.
# Kinematic stand-in of spec §4.5. Numbers: shared/spec/original-system.md §1, §4 (the
# authors' code `amos_rl_ico_mg`). Distances are 0.1 * metres (linear sensor).
name: exp3
description: AMOS II, 5 targets, 4 boxes; d~ goal sphere, d~ white sphere SE, theta~ white sphere SW
seeds: 60
conditions:
  with_ico: {ico.enabled: true}
paper:
  with_ico: {mean: 346, sd: 265, source: "paper Sect. 4.3"}
authors:
  with_ico: {mean: 346.72, sd: 265.23, source: "AVG_trials.txt, n=60"}

paper_variant:
  exploration.zeta: 0.04      # the paper's value (the code uses 0.4)
  exploration.v1_scale: 1.0
  exploration.v0_scale: 1.0

arena:
  x_range: [-0.5, 7.5]
  y_range: [-7, 1]
  wall_thickness: 0.125
  wall_height: 0.5
  boxes:
    - {centre: [4.3, -5.5], size: [2.125, 0.4], yaw_deg: 60, height: 0.5}
    - {centre: [6.0, -2.5], size: [3.125, 0.4], yaw_deg: 0, height: 0.5}
    - {centre: [3.25, -2.5], size: [2.125, 2.125], yaw_deg: 45, height: 0.5}
    - {centre: [1.5, -6.5], size: [3.875, 1.25], yaw_deg: 180, height: 0.5}
  landmarks:
    - {name: S1, position: [5.0, -3.7], height: 0.45, radius: 0.1, role: subgoal}
    - {name: S2, position: [3.0, -4.7], height: 0.45, radius: 0.1, role: subgoal}
    - {name: S3, position: [0.5, -3.0], height: 0.45, radius: 0.1, role: subgoal}
    - {name: S4, position: [1.5, -0.5], height: 0.45, radius: 0.1, role: subgoal}
    - {name: G5, position: [4.3, -0.5], height: 0.7, radius: 0.2, role: goal}
    - {name: W1, position: [8.0, -7.0], height: 0.45, radius: 0.1, role: transmitter}
    - {name: W2, position: [-1.0, -7.0], height: 0.45, radius: 0.1, role: transmitter}
    - {name: GREEN, position: [3.5, 2.0], height: 0.45, radius: 0.1, role: unused}
  sequence: [S1, S2, S3, S4, G5]

robot:
  kind: amos
  dt: 0.1                     # controlinterval 10
  speed: 0.041                # m/s at u = 0, log-fitted
  speed_drop: 0.3             # v = 0.041 (1 - 0.3 |u|)
  turn_rate: 0.14             # rad/s per unit u, clockwise
  start: [6.5, -5.0, 90]
  body_radius: 0.3
  control_interval: 10
  # A hexapod walking obliquely into a wall is turned to face it (its wall-side front legs are
  # blocked); it does not slide along. Measured on the MJX AMOS model (lmnav/envs/mjx_amos.py):
  # `python -m experiments.contact_turn exp3` fits psi' = c sin(phi) towards the wall normal,
  # c = 0.090 rad/s, heading rms 6.7 deg over start headings 100-165 deg (docs/fidelity.md,
  # "robot.contact_turn_rate"). 0 = the plain slide of the previous default.
  contact_turn_rate: 0.09

sensors:
  component_filter: 0.9       # never reset
  distance_filter: 0.9
  bearing_filter: 0.98
  ray_filter: 0.95

inputs:
  - {signal: distance_filtered, landmark: G5, range: [0, 1.5], bases: 6}
  - {signal: distance_filtered, landmark: W1, range: [0, 1.5], bases: 6}
  - {signal: bearing, landmark: W2, range: [-pi, pi], bases: 6}
  - {signal: subgoal, range: [0, 5], bases: 7}

reward:
  radius: 0.04
  steps: 40
  phase_timeout: 1300
  failure_threshold: 0.4
  punish_threshold: 0.04

learning:
  gamma: 0.9999
  critic_lr: 0.05
  actor_lr: 0.03
  actor_clip: 0.8
  td_reward: previous         # delta_t = r_{t-1} + gamma V_t - V_{t-1}
  learn_from_step: 1          # sample 0 of every trial is skipped
  skip_first_trial: true      # the whole first trial's samples are discarded
  first_epoch: 1
  epoch_cap: 2000
  test_every: 10

exploration:
  form: eq7
  zeta: 0.4                   # the code's value; the paper prints 0.04
  gain: 0.999
  s0: 0.5
  v1_scale: 0.5
  v0_scale: 0.5
  update_extrema: before
  clip: 0.8

ico:
  enabled: true
  mu: 0.6
  predictive_range: 0.13
  reflex_range: 0.07
  lock_range: 0.04
  theta_min: 0.2
  w0: 1.0
  clip: 0.8
  lock_release: index_change
  old_input: previous_input
  learn_in_test: false
  blackout_steps: 40

bind:
  final_clip: null            # a + eps is not re-clipped (|u| up to 1.6)
  motor_hold_steps: 0
