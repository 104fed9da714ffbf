# The recipes the shipped checkpoints (this directory's *.zip and *.json) were trained with, in the
# earlier format: keyed by env id, then by algorithm (read with yaml.safe_load; nothing here is
# executed). Each algorithm has its own MDP here; the RL track's recipes, one MDP for all, are
# agents/rl/hyperparams/{ppo,sac,td3}.yml. Each env section holds:
#   env_kwargs: keyword arguments for gym.make(env_id, ...) during training
#   transform:  the fixed observation/action scaling between the env and the policy network
#               (agents.rl.common.PolicyTransform): error_gain multiplies the tracking error and the
#               reference preview (m -> policy units), action_scale multiplies the policy's output
#               before it reaches the env (rate mode: 1.0 is the full pi/16 rad per step); also
#               drop (observation groups the policy does not see), velocity_gain, prev_action
#               (the previous action appended to the input), action_repeat and unreached_weight,
#               all off by default (see PolicyTransform)
#   ppo / sac / td3: n_envs, policy_kwargs (net_arch, activation_fn by name) and any other
#               keyword of the stable-baselines3 class; "action_noise_std" (TD3) becomes Gaussian
#               exploration noise of that standard deviation. An algorithm's own "env_kwargs" or
#               "transform" mapping overrides the env section's, key by key.
#
# Why the shared settings: in action_mode "position" the action at step t sets the pulley angles, and
# so almost directly the end effector at t + 1 (stiff cables, the backlash held by gravity): the
# policy learns a smooth static map from the reference (in the observation, metres) to pulley angles,
# with a nearly immediate reward, hence gamma 0.9. The full pulley range is needed (holding angles
# reach ~2.4 rad), so action_scale is 1. error_gain 20 maps 5 cm of tracking error to 1. Short (5 s)
# training episodes give more starting poses per step. What each setting measured is in
# docs/rl_tuning.md, docs/rl_tuning_accel.md and docs/leaderboard.md.
#
# n_timesteps (env steps of 5 ms) and seed make each entry a complete recipe:
#   python -m agents.rl.train --algo ALGO --env ENV_ID --out DIR
# trains it (--timesteps and --seed override them; the leaderboard's budgets set their own length).
# The CDRA-Track-v0 entries are the shipped checkpoints' (agents/rl/checkpoints/*.json, checked by
# tests/test_agents.py); the other envs were never tuned and take the same lengths.

_transform: &transform
  error_gain: 20.0
  action_scale: 1.0

_sac: &sac
  n_timesteps: 300000
  seed: 0
  n_envs: 1
  learning_rate: 0.0007
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.9
  tau: 0.02
  train_freq: 4
  gradient_steps: 2
  ent_coef: auto
  # SB3's default target entropy (-3, one nat per action) means a pulley noise of ~0.3 rad in
  # position mode (~30 cm at the end effector); -12 sets it near 1 cm, the precision sought.
  target_entropy: -12.0
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

_td3: &td3
  n_timesteps: 200000
  seed: 0
  n_envs: 1
  learning_rate: 0.001
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.9
  tau: 0.005
  train_freq: 4
  gradient_steps: 2
  policy_delay: 2
  action_noise_std: 0.01  # x pi rad in position mode: ~3 cm at the end effector
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

_ppo: &ppo
  n_timesteps: 1500000
  seed: 0
  n_envs: 4
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.9
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: true
  sde_sample_freq: 4
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -4.0  # std 0.018 x pi rad of pulley noise, ~2 cm at the end effector

# The main setting: random smooth references, evaluated on the paper tasks (generalisation).
CDRA-Track-v0: &track
  env_kwargs:
    duration: 5.0
    action_mode: position
  transform: *transform
  # PPO in rate mode over the whole joint range (sweep variant ppo-rate).
  ppo:
    <<: *ppo
    env_kwargs: {action_mode: rate, amplitude: 1.0, smooth_weight: 0.01}
    transform: {prev_action: true}
    policy_kwargs:
      net_arch: [64, 64]
      activation_fn: tanh
      log_std_init: -2.0  # std 0.14 of the rate limit
  # SAC in acceleration mode over the whole joint range (sweep variant accel-sac-amp1 in
  # agents/rl/sweep_accel.yaml): a bounded pulley acceleration keeps the links on their cables
  # whatever the policy or its exploration does; SB3's default target entropy, as exploration noise
  # is harmless there. The shipped model is this run's checkpoint at 275k steps
  # (checkpoints/rl_model_275000_steps.zip, chosen as the "selection" of its .json says).
  sac:
    <<: *sac
    seed: 1
    env_kwargs: {action_mode: acceleration, amplitude: 1.0, smooth_weight: 0.0}
    gamma: 0.95
    target_entropy: auto
  # TD3 in position mode, the env section's settings (rate mode, sweep variants rate-*, is not
  # what the shipped TD3 was trained with).
  td3: *td3

# The second, labelled setting: training on the paper task itself. SAC as on CDRA-Track-v0, in
# acceleration mode (sweep variants task-rhombus-accel and task-circle-accel); PPO and TD3 in
# position mode, never tuned in this setting.
_sac_task: &sac_task
  <<: *sac
  env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
  gamma: 0.95
  target_entropy: auto

CDRA-Rhombus-v0: &rhombus
  env_kwargs:
    action_mode: position
  transform: *transform
  ppo: *ppo
  sac: *sac_task
  td3: *td3

CDRA-Circle-v0: &circle
  env_kwargs:
    action_mode: position
  transform: *transform
  ppo: *ppo
  sac: *sac_task
  td3: *td3

# The harder worlds (cdra_gym.envs.presets): each task's settings above, never tuned there.
CDRA-Track-Horizontal-v0: *track
CDRA-Track-SoftCable-v0: *track
CDRA-Track-Randomized-v0: *track
CDRA-Rhombus-Horizontal-v0: *rhombus
CDRA-Rhombus-SoftCable-v0: *rhombus
CDRA-Rhombus-Randomized-v0: *rhombus
CDRA-Circle-Horizontal-v0: *circle
CDRA-Circle-SoftCable-v0: *circle
CDRA-Circle-Randomized-v0: *circle
