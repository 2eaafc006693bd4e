# Experiment 4: the authors' long-distance NIMM arena (`nimm/nimm_rl_ico_mg_large_environment`,
# probably the paper's SVideo2): 110 m arena, 10 subgoals + goal, 6 boxes, three transmitters,
# control period 0.04 s, 1500 RBF units. The paper does not describe it. Numbers:
# shared/spec/exp4-long-distance.md (its §4.8 table, item by item: docs/exp4.md).
name: exp4
description: NIMM, 11 targets, 6 boxes, long distance; 0.1 d~ to T1/T2 and theta~ to T3 as inputs
seeds: 60
conditions:
  with_ico: {ico.enabled: true}
authors:
  with_ico: {mean: 168.67, sd: 74.69, source: "Results_ENV1_22_10.txt, n=30 (population sd)"}

arena:
  # Playground length 110 centred at (-20, 23): inner wall faces at +-55 m
  x_range: [-75, 35]
  y_range: [-32, 78]
  wall_thickness: 0.5
  wall_height: 0.5
  boxes:                      # spec exp4 §4.1 (code names b1..b6); yaw CCW; pi/3.5 = 51.43 deg
    - {centre: [15, -17], size: [23.5, 3], yaw_deg: 60, height: 1.0}
    - {centre: [1, 0], size: [13.5, 3], yaw_deg: 51.42857142857143, height: 1.0}
    - {centre: [-1, 9], size: [71, 3], yaw_deg: 180, height: 1.0}
    - {centre: [-5, -15], size: [23, 3], yaw_deg: 180, height: 1.0}
    - {centre: [-25, -1], size: [18.5, 3], yaw_deg: 51.42857142857143, height: 1.0}
    - {centre: [-50, -4], size: [33, 13], yaw_deg: 51.42857142857143, height: 1.0}
  # given z 3 + the PassiveSphere +r quirk: centres 3.5 m (r 0.5) and 4.0 m (goal, r 1);
  # none of the 14 angle (or distance) low-passes is reset between trials (spec exp4 §4.5)
  landmarks:
    - {name: S1, position: [23, -4], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S2, position: [10, -2], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S3, position: [-2, -9], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S4, position: [-15, -6], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S5, position: [-30, -13], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S6, position: [-45, -17], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S7, position: [-54, -25], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S8, position: [-66, -22], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S9, position: [-69, -10], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: S10, position: [-65, 2], height: 3.5, radius: 0.5, role: subgoal, bearing_reset: false}
    - {name: G11, position: [-55, 10], height: 4.0, radius: 1.0, role: goal, bearing_reset: false}
    - {name: T1, position: [35, -33], height: 3.5, radius: 0.5, role: transmitter, bearing_reset: false}
    - {name: T2, position: [-75, -33], height: 3.5, radius: 0.5, role: transmitter, bearing_reset: false}
    - {name: T3, position: [-66, 15], height: 3.5, radius: 0.5, role: transmitter, bearing_reset: false}
  sequence: [S1, S2, S3, S4, S5, S6, S7, S8, S9, S10, G11]

robot:
  kind: nimm
  dt: 0.04                    # controlinterval 4 x simstepsize 0.01
  control_interval: 4
  speed: 1.136                # m/s, greedy-log median (spec exp4 §4.2)
  turn_rate: 4.35             # rad/s per unit u, log fit over |u| <= 0.043
  speed_lag: 0.28             # s: the start from rest after a teleport, fitted to the authors' rebuilt simulation (0.31 m lost; docs/fidelity.md)
  turn_lag: 0.04              # s: first-order lag of the yaw rate, fitted to the authors' rebuilt simulation (docs/fidelity.md)
  start: [27, -15, 90]        # trial #0, heading north
  reset: [26, -15, 90]        # every later trial: the original code's place() (spec exp4 §4.1, [inferred])
  body_radius: 0.5
  contact_depth: 0.05         # m: the centre stops 0.45 m from a face it drives into head-on, as in the authors' rebuilt simulation (0.053 measured; docs/fidelity.md)
  noise: 0.05
  noise_coef: 0.9

sensors:
  bearing_filter: 0.95
  ray_filter: 0.99            # tau 100 steps = 4 s
  ray_inside: exit            # a ray starting inside a wall/box sees it from its far side, as ODE's (docs/fidelity.md)
  distance_filter: 0.95       # d~ of the RL distance inputs
  distance_filter_reset: false

inputs:
  - {signal: distance_filtered, landmark: T1, scale: 0.1, range: [0, 1.3], bases: 5}
  - {signal: distance_filtered, landmark: T2, scale: 0.1, range: [0, 1.3], bases: 5}
  - {signal: bearing, landmark: T3, range: [-pi, pi], bases: 5}
  - {signal: subgoal, range: [0, 11], bases: 12}

reward:
  radius: 0.02
  steps: 70
  phase_timeout: 500
  failure_threshold: 0.8
  punish_threshold: 0.5
  punishment: 2

learning:
  gamma: 0.9999
  critic_lr: 0.08
  actor_lr: 0.02
  actor_clip: null            # the actor output is not clipped
  sample_clip: 1.0            # e = clip(u - a, +-1), u before the final clip
  td_reward: current
  learn_from_step: 11
  first_epoch: 0
  epoch_cap: 1000             # "E > 1000" in the code: the same censoring (docs/exp4.md)
  test_every: 10
  update: batch               # spec §1.6 (frozen weights, samples applied at the next trial start)

exploration:
  form: eq7                   # eps = 0.15 m Phi
  zeta: 0.15
  gain: 0.992                 # constant
  s0: 0.4
  v1_scale: 0.5               # V1 = Vmax / 2
  v0_scale: 0.5               # V0 = Vmin / 2
  update_extrema: before
  clip: 0.2
  vmax_init: 0.01
  vmin_init: -0.01
  reset_step_evaluations: 2   # get_exploration also runs in the reset branch

ico:
  enabled: true
  mu: 0.3
  predictive_range: 0.07
  reflex_range: 0.03
  lock_range: 0.004
  theta_min: 0.05
  w0: 1.0
  clip: 0.2
  lock_release: index_or_out
  old_input: previous_input
  learn_in_test: true

bind:
  final_clip: 1.0             # u = clip(bind, +-1); no other bind clip
  motor_hold_steps: 11
