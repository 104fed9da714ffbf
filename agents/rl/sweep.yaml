# Variants of the RL setup, each a set of overrides of one env section of sweep_base.yaml (the
# hyperparams.yaml of the time the sweep was run; "base" in defaults names that file)
# (env_kwargs, transform, and "hyperparams" for the algorithm's keywords; each section merged key by
# key, a key's value replaced whole). Read with yaml.safe_load by agents.rl.sweep; nothing here is
# executed. Run: python -m agents.rl.sweep --out runs/sweep --docs docs/rl_tuning.md
defaults:
  base: sweep_base.yaml
  algo: td3
  env_id: CDRA-Track-v0
  timesteps: 100000
  seed: 0

notes: |
  - Most rows are one training seed, and one seed says little. Three seeds of `base` (TD3 in
    position mode, seeds 0-2) give 5.6e-3 to 1.1e-2 on the rhombus; three of `rate` give 3.7e-3
    to 6.8e-3 (means: base 8.7e-3 rhombus, 6.3e-3 circle; rate 5.3e-3 and 5.4e-3). Rate mode
    is the one change measured better over several seeds. No variant comes near the 1e-3
    target: on its worse task each single run lands between 5.1e-3 and 4.4e-2 m^2.
  - The commands chatter. In position mode an action sets the pulley target, but a pulley moves
    at most pi/16 rad in a step, so every command farther away than that has the same effect;
    the critic is flat there, and the deterministic actors' commands do sit far outside one
    step's reach and flip from side to side like a relay (chatter 0.8 for `base`: the command
    moves by 0.8 pi rad per step on average). A larger
    action-change weight with the previous action in the input cuts the chatter to 0.2
    (`d-smooth1`) without lowering the error.
  - Rate mode (`rate`: the action is the pulley speed) has no flat region and gives similar
    errors. Scaling the rate down bounds the relay's amplitude; at a quarter of the rate limit
    (`rate-scale025`) the chatter falls to 0.15 at a similar error, at a tenth (`rate-scale01`)
    the policy learned far less in the same number of steps.
  - A feedforward policy that sees only the reference point (`ff`) learned a constant action;
    the arm is redundant (three joints for a point in the plane) and the effect of an action
    depends on where the pulleys are, which it does not see. Adding the pulley angles
    (`ff-pulleys`) helps, but it stays among the worst rows.
  - What the paper tasks add: both start at the stretched home pose (all joints 0, the end of
    the reach, a singular pose), and the rhombus's left vertex needs every joint at its stop.
    On the leaderboard's held-out random references, which stay within 0.6 of the joint range,
    the same policies do several times better (docs/leaderboard.md).
  - Not tried here: several seeds per variant, runs of 1M steps or more for TD3 and SAC (the
    full budget), and residual policies on top of a model-based controller, which would make
    a different kind of baseline.

# The settings most variants build on: references over the whole joint range, the previous action
# in the policy input (the action-change reward term depends on it) and a 10x larger action-change
# weight.
_d: &d
  env_kwargs: &d_env {amplitude: 1.0, smooth_weight: 0.1}
  transform: &d_tf {prev_action: true}

_rate: &rate
  env_kwargs: &rate_env {amplitude: 1.0, smooth_weight: 0.01, action_mode: rate}
  transform: *d_tf

variants:
  base:
    description: "none: sweep_base.yaml as it is (position mode, references within 0.6 of the joint range)"
  base-s1:
    description: "base, training seed 1 (the seed-to-seed spread)"
    seed: 1
  base-s2:
    description: "base, training seed 2"
    seed: 2
  no-speeds:
    description: "policy input without ee position, speeds and cable deflection"
    transform: {drop: [ee, pulley_speeds, joint_speeds, deflection]}
  error-only:
    description: "policy input: reference and errors only (no arm state)"
    transform: {drop: [ee, pulley_angles, pulley_speeds, joint_angles, joint_speeds, deflection]}
  amp1:
    description: "training references over the whole joint range (amplitude 1.0)"
    env_kwargs: {amplitude: 1.0}
  d:
    description: "amp1 + previous action in the input + smooth_weight 0.1"
    <<: *d
  d-smooth1:
    description: "d with smooth_weight 1.0"
    env_kwargs: {<<: *d_env, smooth_weight: 1.0}
    transform: *d_tf
  d-256:
    description: "d with 256x256 networks"
    <<: *d
    hyperparams: {policy_kwargs: {net_arch: [256, 256], activation_fn: relu}}
  d-utd1:
    description: "d with one gradient step per env step (train_freq 1, gradient_steps 1)"
    <<: *d
    hyperparams: {train_freq: 1, gradient_steps: 1}
  d-tnoise:
    description: "d with target policy noise 0.02 (clip 0.05) instead of SB3's 0.2 (0.5)"
    <<: *d
    hyperparams: {target_policy_noise: 0.02, target_noise_clip: 0.05}
  d-tnoise-g05:
    description: "d-tnoise with gamma 0.5"
    <<: *d
    hyperparams: {target_policy_noise: 0.02, target_noise_clip: 0.05, gamma: 0.5}
  ff:
    description: "amp1, policy input: the reference point only (pure feedforward)"
    env_kwargs: {<<: *d_env, smooth_weight: 0.01}
    transform: {drop: [ee, error, preview, pulley_angles, pulley_speeds, joint_angles, joint_speeds, deflection]}
  ff-pulleys:
    description: "ff plus the pulley angles"
    env_kwargs: {<<: *d_env, smooth_weight: 0.01}
    transform: {drop: [ee, error, preview, pulley_speeds, joint_angles, joint_speeds, deflection]}
  rate:
    description: "rate mode (action = pulley speed), amp1, previous action in the input"
    <<: *rate
  rate-s1:
    description: "rate, training seed 1"
    <<: *rate
    seed: 1
  rate-s2:
    description: "rate, training seed 2"
    <<: *rate
    seed: 2
  rate-smooth03:
    description: "rate with smooth_weight 0.3"
    env_kwargs: {<<: *rate_env, smooth_weight: 0.3}
    transform: *d_tf
  rate-scale025:
    description: "rate with action_scale 0.25 (a quarter of the rate limit) and exploration noise 0.05"
    <<: *rate
    transform: {prev_action: true, action_scale: 0.25}
    hyperparams: {action_noise_std: 0.05}
  rate-scale01:
    description: "rate with action_scale 0.1 and exploration noise 0.05"
    <<: *rate
    transform: {prev_action: true, action_scale: 0.1}
    hyperparams: {action_noise_std: 0.05}
  rate-256:
    description: "rate with 256x256 networks, 200k steps"
    <<: *rate
    timesteps: 200000
    hyperparams: {policy_kwargs: {net_arch: [256, 256], activation_fn: relu}}
  ppo-rate:
    description: "PPO, rate settings, initial log std -2 (exploration ~0.14 of the rate limit), 1.5M steps"
    <<: *rate
    algo: ppo
    timesteps: 1500000
    hyperparams: {policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -2.0}}
