# Variants of the RL setup, each a set of overrides of one env section of sweep_base.yaml (the
# hyperparams.yaml of the time the sweep was run; "base" in defaults names that file)
# (env_kwargs, transform, and "hyperparams" for the algorithm's keywords; each section merged key by
# key, a key's value replaced whole). Read with yaml.safe_load by agents.rl.sweep; nothing here is
# executed. Run: python -m agents.rl.sweep --out runs/sweep --docs docs/rl_tuning.md
# The results and their reading (notes) are stored in docs/rl_tuning/sweep.json, the page's record.
defaults:
  base: sweep_base.yaml
  algo: td3
  env_id: CDRA-Track-v0
  timesteps: 100000
  seed: 0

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
