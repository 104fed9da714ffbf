# Residual SAC recipes (agents.rl.residual), in rl-baselines3-zoo's own format (keyed by env id;
# read with yaml.safe_load by agents.rl.common, and by rl-zoo itself):
#
#   python -m rl_zoo3.train --algo sac --env CDRA-Track-v0 --gym-packages cdra_gym -conf agents/rl/hyperparams/residual-sac.yml
#   python -m agents.rl.train --algo residual-sac --env CDRA-Track-v0 --out runs/residual-sac
#
# The MDP is the RL track's (sac.yml's env_kwargs and TrackingErrorGain, entry by entry; the SAC
# settings are sac.yml's too: tests/test_residual_rl.py checks both), with one wrapper first: the
# env receives the base controller's action plus `scale` times the policy's, clipped to the action
# space (agents.rl.residual.ResidualAction).
#   - base ik-bc: the inverse kinematics behind the inverse deadband (agents.classical), acting in
#     the track's acceleration mode through its braking servo (agents.classical.BrakingServo);
#   - scale 0.1: a policy action of 1 changes a pulley's speed by 0.1 * accel_limit * dt on top of
#     the base's (a tenth of the action range: the correction, not a second controller).
#     The quick board's 5 trainings on CDRA-Track-v0 (git 05c6fe9, ungated, the base through the
#     one-step inverse), scored at other scales (agents.make("residual-sac", path=DIR, scale=S);
#     mean MSE, m^2, at S = 0 / 0.05 / 0.1 / 0.2): where the base tracks, the correction only added
#     error (rhombus 2.0e-7 / 2.5e-7 / 4.3e-7 / 1.2e-6, circle-randomized 2.8e-8 / 9.5e-8 / 2.9e-7 /
#     1.1e-6); where it failed, it mended part of it (rhombus-softcable 0.52 / 0.29 / 0.16 / 0.17);
#   - gate 0.05 m: the correction is weighted by min(1, tracking error / 5 cm) (the error the
#     track's TrackingErrorGain maps to 1), so it fades where the base tracks. One training each
#     (seed 0, 400k steps), on validation references (env seeds from 2001; geometric-mean MSE, m^2,
#     base / gated / ungated): CDRA-Track-v0 shapes (12) 3.70e-7 / 3.71e-7 / 8.22e-7, random
#     references at amplitude 1.0 (8) 7.3e-5 / 7.4e-5 / 7.9e-5, CDRA-Track-SoftCable-v0 shapes (8)
#     1.87e-4 / 1.90e-4 / 1.78e-4, CDRA-Track-Horizontal-v0 shapes (6) 0.217 / 0.188 / 0.217.
# Training runs on the batched plant, the base controllers arm by arm
# (agents.rl.residual.VecResidualAction; rl-zoo wraps each env of its DummyVecEnv instead).

_mdp_random: &mdp_random
  env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, duration: 20.0, amplitude: 1.0, family: mixed}
  env_wrapper:
    - agents.rl.residual.ResidualAction: {base: ik-bc, scale: 0.1, gate: 0.05}
    - cdra_gym.wrappers.TrackingErrorGain: {gain: 20.0}

_mdp_fixed: &mdp_fixed
  env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
  env_wrapper:
    - agents.rl.residual.ResidualAction: {base: ik-bc, scale: 0.1, gate: 0.05}
    - cdra_gym.wrappers.TrackingErrorGain: {gain: 20.0}

_sac: &sac
  n_timesteps: 2000000
  policy: MlpPolicy
  n_envs: 64  # as sac.yml (the batched plant, the base controllers arm by arm)
  learning_rate: 0.0007
  buffer_size: 1000000
  learning_starts: 2000
  batch_size: 256
  gamma: 0.95
  tau: 0.02
  train_freq: 1
  gradient_steps: 4  # per step of the 64 envs: one update per 16 env steps
  ent_coef: auto
  target_entropy: auto
  policy_kwargs:
    net_arch: [64, 64]

# Random references (the track's training envs)
CDRA-Track-v0:
  <<: [*sac, *mdp_random]
  gradient_steps: 8  # as sac.yml's on this id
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
