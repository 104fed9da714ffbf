# SAC recipes of the RL track, in rl-baselines3-zoo's own format (keyed by env id; read with
# yaml.safe_load by agents.rl.common, and by rl-zoo itself):
#
#   python -m rl_zoo3.train --algo sac --env CDRA-Track-v0 --gym-packages cdra_gym -conf agents/rl/hyperparams/sac.yml
#   python -m agents.rl.train --algo sac --env CDRA-Track-v0 --out runs/sac
#
# The MDP is the same for every algorithm (ppo.yml, sac.yml and td3.yml agree on it entry by entry;
# tests/test_rl_track.py checks it): the registered env with `env_kwargs` and the one public wrapper
# of `env_wrapper`, nothing hidden between the env and the network.
#   - action_mode acceleration: the action changes each pulley's speed by at most accel_limit * dt,
#     so no action, and no exploration noise, can jerk the arm off its cables (docs/rl_tuning_accel.md
#     measured SAC ahead in this mode);
#   - smooth_weight 0: in this mode the action already is the change of the pulley speed;
#   - accel_limit the env's 20 rad/s^2 (not written: the default). It bounds the Horizontal world: a
#     pulley needs 0.46 s to cross the backlash at 20, and ik-bc acting in this mode is 0.06-0.27 m^2
#     there (ik-bc in rate mode 1e-5), 100x below hold only from 1280 (docs/accel_limit.md). SAC at
#     higher limits, 5 seeds x 400k steps, on validation shapes (python -m agents.rl.validate, env
#     seeds from 2001): CDRA-Track-Horizontal-v0 1.9e-2 at 20, 7.3e-3 at 320, 7.9e-3 at 1280;
#     CDRA-Track-v0 6.6e-4 at 20, 5.1e-3 at 320, 5.0e-3 at 1280. No one limit serves both: 20 kept, for every env id
#     of the track for now. Not settled: on validation shapes 1280 is 2.5x better for SAC and 12x for
#     TD3 in the Horizontal world (td3.yml), and PPO, which does not learn at 20, learns at 1280 in
#     both worlds (0.64 -> 0.019 on CDRA-Track-v0, ppo.yml); not yet measured on a board;
#   - on the random-reference ids, 20 s training references (random curves over the whole joint
#     range, amplitude 1.0: the paper tasks need joints near their limits), as the paper tasks last 20 s: on 5 s
#     references a policy never meets the poses an arm drifts into later (joints on their stops, a
#     pulley at the end of its range); measured on an earlier main (seeds 0 and 1, 4 validation
#     references of 20 s, rows not stored) SAC's MSE was 3.1e-4 and 2.2e-4 trained on 20 s
#     references against 9.0e-4 and 4.8e-3 trained on 5 s ones;
#   - the mixed family (CDRA-Track-v0's family argument): on each reset a random curve or a random
#     shape of the paper's kind (polygons and ellipses from the paper's start point; the rhombus and
#     circle never among them), at even odds. SAC, 5 seeds x 400k steps, was trained on curves
#     alone, on shapes alone and on the mix, and validated on shapes and on curves (python -m
#     agents.rl.validate, 32 references of 20 s from env seeds 2001 on, never a training draw):
#     shapes alone did best on shapes and worst on curves, curves alone the other way round; the mix
#     had the least geometric mean of its two MSEs (and of shapes twice against curves once, as the
#     leaderboard has two paper tasks to one of held-out curves), a rule set once the runs were
#     seen. docs/rl_track_tuning.md, "Validation of the recipes", has every run;
#   - slip_weight 0 (the env's default): amplitude 1.2 with slip_weight 1.0 was tried, SAC 5 seeds x
#     400k steps, and lost on the validation shapes of the paper's kind (python -m agents.rl.validate
#     --family shapes), the validation set whose ranking of runs follows the paper tasks', though it
#     won on random references, whose ranking does not: docs/rl_track_tuning.md, "Validation of the
#     recipes", has every run and the rank correlations;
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

_sac: &sac
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 64  # the batched plant: 8x the env steps of 8 envs in the same wall time (the updates dominate)
  learning_rate: 0.0007
  buffer_size: 1000000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.95
  tau: 0.02
  train_freq: 1
  # gradient_steps 8 was tried (5 seeds x 400k steps on CDRA-Track-v0, python -m agents.rl.validate):
  # validation shapes 6.6e-4 against 4's 1.5e-3, random references 4.3e-3 against 5.6e-3, at twice the
  # training time (283 s against 141 s a run on 2 cores): CDRA-Track-v0 takes it (below). The other
  # ids keep 4: 8 was validated on CDRA-Track-v0 alone, and on every SAC env it would add about 27
  # min to the quick budget (docs/leaderboard.md has what it cost there).
  gradient_steps: 4  # per step of the 64 envs: one update per 16 env steps
  ent_coef: auto
  target_entropy: auto
  policy_kwargs:
    net_arch: [64, 64]

# Random references (the track's training envs)
CDRA-Track-v0:
  <<: [*sac, *mdp_random]
  gradient_steps: 8  # one update per 8 env steps: validated above
CDRA-Track-Horizontal-v0:
  <<: [*sac, *mdp_random]
CDRA-Track-SoftCable-v0:
  <<: [*sac, *mdp_random]
CDRA-Track-Randomized-v0:
  <<: [*sac, *mdp_random]

# The paper tasks themselves (the leaderboard's `task` variant)
CDRA-Rhombus-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Rhombus-Horizontal-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Rhombus-SoftCable-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Rhombus-Randomized-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Circle-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Circle-Horizontal-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Circle-SoftCable-v0:
  <<: [*sac, *mdp_fixed]
CDRA-Circle-Randomized-v0:
  <<: [*sac, *mdp_fixed]
