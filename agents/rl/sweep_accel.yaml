# The second sweep: the acceleration action mode (CDRA envs' action_mode "acceleration": the action
# changes the pulley speed, at most accel_limit = 20 rad/s^2 by default), measured after sweep.yaml's
# variants in position and rate mode. Same format and base file as sweep.yaml.
# Run: python -m agents.rl.sweep --variants agents/rl/sweep_accel.yaml --out runs/sweep --docs docs/rl_tuning_accel.md
# The results and their reading (notes) are stored in docs/rl_tuning_accel/sweep.json, the page's record.
defaults:
  base: sweep_base.yaml
  algo: sac
  env_id: CDRA-Track-v0
  timesteps: 100000
  seed: 0

variants:
  accel-sac:
    description: "SAC in acceleration mode (action = change of pulley speed, at most 20 rad/s^2), no action-change term, gamma 0.95, SB3's default target entropy (-3)"
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-sac-s1:
    description: "accel-sac, training seed 1"
    seed: 1
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-ppo-amp1:
    description: "PPO in acceleration mode over the whole joint range, gamma 0.95, initial log std -1 (exploration ~0.4 of the acceleration limit), 500k steps"
    algo: ppo
    timesteps: 500000
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0}
    hyperparams: {gamma: 0.95, policy_kwargs: {net_arch: [64, 64], activation_fn: tanh, log_std_init: -1.0}}
  accel-sac-amp1:
    description: "accel-sac with training references over the whole joint range (amplitude 1.0)"
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-sac-amp1-s1:
    description: "accel-sac-amp1, training seed 1"
    seed: 1
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-sac-amp1-g098:
    description: "accel-sac-amp1 with gamma 0.98 (a 0.25 s horizon instead of 0.1 s)"
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0}
    hyperparams: {gamma: 0.98, target_entropy: auto}
  accel-td3-amp1:
    description: "TD3 in acceleration mode over the whole joint range, gamma 0.95, exploration noise 0.1"
    algo: td3
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0}
    hyperparams: {gamma: 0.95, action_noise_std: 0.1}
  accel-sac-amp12:
    description: "accel-sac with training references of amplitude 1.2, clipped at the joint limits (a joint on its stop ~20% of the time, as on the paper tasks)"
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.2}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-sac-amp12-s1:
    description: "accel-sac-amp12, training seed 1"
    seed: 1
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.2}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  task-rhombus-accel:
    description: "the second setting: SAC trained on CDRA-Rhombus-v0 itself, acceleration mode, gamma 0.95"
    env_id: CDRA-Rhombus-v0
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  task-circle-accel:
    description: "the second setting: SAC trained on CDRA-Circle-v0 itself, acceleration mode, gamma 0.95"
    env_id: CDRA-Circle-v0
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-sac-amp1-d20:
    description: "accel-sac-amp1 with 20 s training episodes (as long as the paper tasks) instead of 5 s"
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0, duration: 20.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
  accel-sac-amp1-300k-s1:
    description: "accel-sac-amp1 (the shipped SAC's setting), 300k steps, training seed 1"
    seed: 1
    timesteps: 300000
    env_kwargs: {action_mode: acceleration, smooth_weight: 0.0, amplitude: 1.0}
    hyperparams: {gamma: 0.95, target_entropy: auto}
