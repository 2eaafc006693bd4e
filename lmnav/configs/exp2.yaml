# Experiment 2 of Zeidan et al. (SAB 2014): NIMM in a complex arena with three boxes,
# four targets and three transmitters outside the walls. Numbers: shared/spec/original-system.md
# §1, §3 (the authors' code `nimm_rl_ico_mg_complex_environment`).
name: exp2
description: NIMM, 4 targets, 3 boxes, transmitter distances T1/T2 and T3 bearing as inputs
seeds: 60
conditions:
  with_ico: {ico.enabled: true}
paper:
  with_ico: {mean: 258, sd: 161, source: "paper Sect. 4.2"}
authors:
  with_ico: {mean: 258.0, sd: 161.05, source: "Results_ENV2.txt, n=40"}

paper_variant:
  exploration.v1_scale: 1.0   # Eq. 10 with Vmax and Vmin as printed
  exploration.v0_scale: 1.0

arena:
  x_range: [-8, 32]
  y_range: [-32, 8]
  wall_thickness: 0.5
  wall_height: 0.5
  boxes:
    - {centre: [16, -22], size: [13.5, 3], yaw_deg: 60, height: 1.0}
    - {centre: [5, -10], size: [13.5, 3], yaw_deg: 90, height: 1.0}
    - {centre: [19, -5], size: [25, 3], yaw_deg: 180, height: 1.0}
  # none of the Exp. 2 angle low-passes are reset between trials (spec §1.10)
  landmarks:
    - {name: S1, position: [14, -16], height: 1.0, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S2, position: [-1, -15], height: 1.0, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S3, position: [9, 2], height: 1.0, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: G4, position: [25, 2], height: 1.5, radius: 1.0, role: goal, bearing_reset: false}
    - {name: T1, position: [33, -30], height: 1.0, radius: 0.5, role: transmitter, bearing_reset: false}
    - {name: T2, position: [-10, -30], height: 1.0, radius: 0.5, role: transmitter, bearing_reset: false}
    - {name: T3, position: [-10, 0], height: 1.0, radius: 0.5, role: transmitter, bearing_reset: false}
  sequence: [S1, S2, S3, G4]

robot:
  kind: nimm
  dt: 0.02                    # controlinterval 2
  speed: 1.13
  turn_rate: 4.33             # log-measured for Exp. 2
  speed_lag: 0.05             # s: starts each trial at rest, full speed in ~0.2 s (spec §8)
  start: [27, -23, 90]
  body_radius: 0.5
  control_interval: 2

sensors:
  bearing_filter: 0.9
  ray_filter: 0.99

inputs:
  - {signal: distance, landmark: T1, range: [0, 2.5], bases: 5}
  - {signal: distance, landmark: T2, range: [0, 2.5], bases: 5}
  - {signal: bearing, landmark: T3, range: [-pi - 0.2, pi + 0.2], bases: 5}
  - {signal: subgoal, range: [0, 5], bases: 7}

reward:
  radius: 0.007
  steps: 50
  phase_timeout: 3500
  failure_threshold: 0.8
  punish_threshold: 0.4

learning:
  gamma: 0.9999
  critic_lr: 0.06
  actor_lr: 0.025
  actor_clip: 0.04
  td_reward: current
  learn_from_step: 11
  first_epoch: 0
  epoch_cap: 2000
  test_every: 10

exploration:
  form: eq10
  zeta: 23
  gain: 0.98
  gain_min: 0.95              # state-dependent gain k = clip(0.98 m, 0.95, 1)
  s0: 0.5
  v1_scale: 0.8
  v0_scale: 0.8
  update_extrema: after
  clip: 0.4

ico:
  enabled: true
  mu: 0.6
  predictive_range: 0.055
  reflex_range: 0.025
  lock_range: 0.006
  theta_min: 0.1
  w0: 1.0
  clip: 0.4
  lock_release: out_of_range
  old_input: previous_input
  learn_in_test: false

bind:
  final_clip: 0.4
  explore_only_clip: 0.04
  explore_add_clip: 0.01
  motor_hold_steps: 11
