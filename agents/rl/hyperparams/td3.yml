# TD3 recipes of the RL track, in rl-baselines3-zoo's own format (keyed by env id; read with
# yaml.safe_load by agents.rl.common, and by rl-zoo itself):
#
#   python -m rl_zoo3.train --algo td3 --env CDRA-Track-v0 --gym-packages cdra_gym -conf agents/rl/hyperparams/td3.yml
#   python -m agents.rl.train --algo td3 --env CDRA-Track-v0 --out runs/td3
#
# The MDP is the same for every algorithm (ppo.yml, sac.yml and td3.yml agree on it entry by entry;
# tests/test_rl_track.py checks it): the registered env with `env_kwargs` and the one public wrapper
# of `env_wrapper`, nothing hidden between the env and the network.
#   - action_mode acceleration: the action changes each pulley's speed by at most accel_limit * dt,
#     so no action, and no exploration noise, can jerk the arm off its cables (docs/rl_tuning_accel.md
#     measured SAC ahead in this mode);
#   - smooth_weight 0: in this mode the action already is the change of the pulley speed;
#   - accel_limit the env's 20 rad/s^2 (sac.yml says why it is kept). TD3 on CDRA-Track-Horizontal-v0,
#     5 seeds x 400k steps, validation shapes (python -m agents.rl.validate, env seeds from 2001):
#     0.11 at 20, 9.3e-3 at 1280; on CDRA-Track-v0 0.016 at 20 (the quick board's models), 0.015 at 320 (docs/accel_limit.md);
#   - on the random-reference ids, 20 s training references (as the paper tasks), of the mixed
#     family: on each reset a random curve over the whole joint range (amplitude 1.0: the paper
#     tasks need joints near their limits) or a random shape of the paper's kind, at even odds.
#     The family, the 20 s and slip_weight 0: sac.yml says what was measured;
#   - cdra_gym.wrappers.TrackingErrorGain (gain 20): the error and preview in units of 5 cm.
# n_timesteps is the recipe's own length (env steps of 5 ms); the leaderboard's budgets set theirs.
# The seed is not part of a recipe (rl-zoo's --seed, agents.rl.train's --seed).

_mdp_random: &mdp_random
  env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, duration: 20.0, amplitude: 1.0, family: mixed}
  env_wrapper:
    - cdra_gym.wrappers.TrackingErrorGain: {gain: 20.0}

_mdp_fixed: &mdp_fixed
  env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
  env_wrapper:
    - cdra_gym.wrappers.TrackingErrorGain: {gain: 20.0}

_td3: &td3
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 64  # the batched plant: 8x the env steps of 8 envs in the same wall time (the updates dominate)
  learning_rate: 0.001
  buffer_size: 1000000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.95
  tau: 0.005
  train_freq: 1
  gradient_steps: 4  # per step of the 64 envs: one update per 16 env steps
  policy_delay: 2
  noise_type: normal
  noise_std: 0.1  # of the acceleration limit
  policy_kwargs:
    net_arch: [64, 64]

# Random references (the track's training envs)
CDRA-Track-v0:
  <<: [*td3, *mdp_random]
CDRA-Track-Horizontal-v0:
  <<: [*td3, *mdp_random]
CDRA-Track-SoftCable-v0:
  <<: [*td3, *mdp_random]
CDRA-Track-Randomized-v0:
  <<: [*td3, *mdp_random]

# The paper tasks themselves (the leaderboard's `task` variant)
CDRA-Rhombus-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Rhombus-Horizontal-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Rhombus-SoftCable-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Rhombus-Randomized-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Circle-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Circle-Horizontal-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Circle-SoftCable-v0:
  <<: [*td3, *mdp_fixed]
CDRA-Circle-Randomized-v0:
  <<: [*td3, *mdp_fixed]
