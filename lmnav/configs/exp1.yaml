# Experiment 1 of Zeidan et al. (SAB 2014): NIMM wheeled robot, 3 targets, no obstacles,
# with vs without the ICO exploration unit. Numbers: shared/spec/original-system.md §1, §2
# (the authors' code `nimm_rl_ico_mg_exp2`). Distances are quadratic sensor units (m^2/1000).
name: exp1
description: NIMM, 3 targets (S1, S2, G3), bearings as inputs, with vs without ICO
seeds: 30                      # per condition: 30 + 30 = 60 runs
conditions:
  with_ico: {ico.enabled: true}
  without_ico: {ico.enabled: false}
paper:
  with_ico: {mean: 63, source: "paper Fig. 2c"}
  without_ico: {mean: 180, source: "paper Fig. 2c"}
authors:
  with_ico: {mean: 53.33, sd: 22.01, source: "Results_RL_wit_ICO_EXP.txt, n=30"}
  without_ico: {mean: 180.56, sd: 126.33, source: "Results_RL_without_ICO_EXP.txt, n=45"}

arena:
  x_range: [-15, 25]
  y_range: [-24, 16]
  wall_thickness: 0.5
  wall_height: 0.5
  boxes: []
  landmarks:
    - {name: S1, position: [-2, -11], height: 3.5, radius: 0.5, role: subgoal}
    - {name: S2, position: [10, -2], height: 3.5, radius: 0.5, role: subgoal}
    # the code forgets to reset the third bearing low-pass between trials (spec §1.10)
    - {name: G3, position: [-2, 7], height: 3.5, radius: 0.5, role: goal, bearing_reset: false}
  sequence: [S1, S2, G3]

robot:
  kind: nimm
  dt: 0.01
  speed: 1.13                 # m/s, log-measured
  turn_rate: 4.12             # rad/s per unit u, clockwise
  speed_lag: 0.05             # s: starts each trial at rest, full speed in ~0.2 s (spec §8)
  start: [5, -21, 90]         # heading north
  body_radius: 0.5
  control_interval: 1
  noise: 0.05
  noise_coef: 0.9

sensors:
  bearing_filter: 0.95
  ray_filter: 0.99

inputs:
  - {signal: bearing, landmark: S1, range: [-pi, pi], bases: 5}
  - {signal: bearing, landmark: S2, range: [-pi, pi], bases: 5}
  - {signal: bearing, landmark: G3, range: [-pi, pi], bases: 5}
  - {signal: subgoal, range: [0, 2], bases: 5}

reward:
  radius: 0.015
  steps: 70
  phase_timeout: 3000
  failure_threshold: 0.8
  failure_exempt_radius: 0.02
  trial_step_cap: 10000

learning:
  # NAMED DEVIATION (docs/fidelity.md): the spec describes a frozen-weight batch update at trial
  # end (update: batch). With it the actor's per-trial step eta * sum(phi^2) reaches 3-8 (> 2, the
  # stability limit) and weights run away (|w_A| up to 1e7; 115 / 259 trials). Applying each
  # sample as it arrives (update: online) reproduces the authors' result files: 59.3 +- 20.3 /
  # 183 +- 129 (files: 53.3 +- 22.0 / 180.6 +- 126.3) with |w_A| ~ 0.4 as logged.
  update: online
  gamma: 0.9999
  critic_lr: 0.05
  actor_lr: 0.02
  actor_clip: null
  td_reward: current
  learn_from_step: 11
  first_epoch: 0
  epoch_cap: 1500
  test_every: 10

exploration:
  form: eq7
  zeta: 0.5
  gain: 0.996
  s0: 0.4
  v1_scale: 1.0
  v0_scale: 0.0
  update_extrema: before
  clip: 0.4

ico:
  enabled: true
  mu: 0.4
  predictive_range: 0.06
  reflex_range: 0.023
  lock_range: 0.008
  theta_min: 0.05
  w0: 1.0
  clip: 0.4
  lock_release: out_of_range
  old_input: same_landmark
  learn_in_test: true

bind:
  final_clip: 0.4
  motor_hold_steps: 11
