# A user-written task: one subgoal and one goal in a small walled arena, no transmitters,
# NIMM robot, bearings to both targets + SD as inputs. Shows the schema; learns in a few dozen trials.
name: minimal
description: NIMM, 1 subgoal + 1 goal, 16 x 16 m arena
seeds: 8
conditions:
  with_ico: {ico.enabled: true}

arena:
  x_range: [-8, 8]
  y_range: [-8, 8]
  landmarks:
    - {name: A, position: [-5, 0], height: 3.5, radius: 0.5, role: subgoal}
    - {name: B, position: [4, 4], height: 3.5, radius: 0.5, role: goal}
  sequence: [A, B]

robot: {kind: nimm, dt: 0.01, speed: 1.13, turn_rate: 4.12, start: [0, -6, 90], body_radius: 0.5}
sensors: {bearing_filter: 0.95, ray_filter: 0.99}

inputs:
  - {signal: bearing, landmark: A, range: [-pi, pi], bases: 5}
  - {signal: bearing, landmark: B, range: [-pi, pi], bases: 5}
  - {signal: subgoal, range: [0, 1], bases: 3}

reward: {radius: 0.015, steps: 70, phase_timeout: 1500, failure_threshold: 0.8, failure_exempt_radius: 0.02}
learning: {gamma: 0.9999, critic_lr: 0.05, actor_lr: 0.02, learn_from_step: 11, epoch_cap: 300, update: online}
exploration: {form: eq7, zeta: 0.5, gain: 0.996, s0: 0.4, v1_scale: 1.0, v0_scale: 0.0, clip: 0.4}
ico: {mu: 0.4, predictive_range: 0.06, reflex_range: 0.023, lock_range: 0.008, theta_min: 0.05, clip: 0.4, learn_in_test: true}
bind: {final_clip: 0.4, motor_hold_steps: 11}
