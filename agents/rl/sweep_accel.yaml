# The second sweep: the acceleration action mode (CDRA envs' action_mode "acceleration": the action
# changes the pulley speed, at most accel_limit = 20 rad/s^2 by default), measured after sweep.yaml's
# variants in position and rate mode. Same format and base file as sweep.yaml.
# Run: python -m agents.rl.sweep --variants agents/rl/sweep_accel.yaml --out runs/sweep --docs docs/rl_tuning_accel.md
defaults:
  base: sweep_base.yaml
  algo: sac
  env_id: CDRA-Track-v0
  timesteps: 100000
  seed: 0

notes: |
  - Why this mode: the NN-MPC needed a bound on the pulley acceleration (docs/mpc.md: a pulley
    speed jump of 2.7 rad/s in one step threw the arm off all three cables). In position and rate
    mode a policy, and its exploration noise, can change a pulley's speed by up to 39 rad/s from
    one 5 ms step to the next, and the chattering RL commands of the first sweep did exactly that.
    In acceleration mode (accel_limit 20 rad/s^2, the MPC's bound) no action can do it: the
    commands of every SAC policy here are smooth: flipping the action from -1 to 1 moves a pulley
    by at most 0.5 mrad more in the next step (under 1 mm at the end effector), against up to
    0.39 rad in position mode.
  - SAC learns the training references far better in this mode: mean training error 10-50 mm per
    5 s episode after 50k-100k steps (amplitude 0.6), against 45-60 mm after 300k in position
    mode (the shipped SAC). TD3 (accel-td3-amp1: 200-500 mm) and PPO (accel-ppo-amp1, 500k
    steps: worse than PPO in rate mode) did not learn it; a TD3 run at amplitude 0.6 was stopped
    at 56k steps with 300-1100 mm. So only SAC moved to this mode in hyperparams.yaml.
  - On the paper tasks the gain is smaller than on the training references, and the seeds differ
    widely. Amplitude 0.6 (accel-sac, -s1): the policies track the first 5 s of both tasks within
    5-20 mm, then wind a pulley far past a link held by its stop (the tasks need joints at
    0.8-1.05 rad, which references within 0.6 of the joint range never ask for) and lose the arm
    for seconds (worst task 8.5e-3 and 6.2e-2). References over the whole joint range
    (accel-sac-amp1, -s1): rhombus 1.28e-3 and 6.67e-3, circle 1.93e-3 and 4.46e-3, the best
    RL rows measured here with 100k steps, and the setting hyperparams.yaml now uses.
  - Longer training in the accel-sac-amp1 setting (hyperparams.yaml's SAC) is what reached the
    target. Four checkpoints were measured: seed 0 at 300k, 600k and 1M steps (one run, resumed)
    and seed 1 at 300k (accel-sac-amp1-300k-s1). Rhombus / circle MSE: seed 0 1.52e-3 / 1.42e-3,
    1.12e-3 / 1.50e-2 and 9.6e-5 / 8.0e-5; seed 1 1.4e-4 / 1.1e-4. So two of the four meet the
    1e-3 target on both tasks, two do not: the spread between runs stays large.
  - The shipped SAC checkpoint is seed 1 at 300k, chosen among the four by the lowest mean MSE
    on 20 fresh CDRA-Track-v0 references of the training distribution (amplitude 1.0, 5 s, seeds
    9000-9019): 2.74e-3, 2.56e-3, 3.63e-3 and 1.56e-3 in the order above (medians 1.6e-3, 2.7e-4,
    1.5e-4, 2.2e-4). It was not chosen by the paper tasks or the held-out references.
  - What did not help: gamma 0.98 instead of 0.95 and 20 s training episodes instead of 5 s (one
    seed each, so weak evidence), and amplitude 1.2 (references clipped at the joint limits, a
    joint on its stop ~20% of the time; two seeds, worst task 3.7e-3 and 9.5e-3: it kept seed 0's
    pulleys off their range but the arm lagged behind the reference).
  - The second setting, training on the paper task itself, did not reach the target either:
    trained on the circle, 1.46e-3 on the circle (and 1.16e-3 on the rhombus, within 16% of the
    target); trained on the rhombus, 5.7e-3 on the rhombus. The circle-trained policy tracks 15 s
    of the circle within 10-40 mm and loses it on the way back to the stretched home pose.
  - The errors that remain grow along the episode. The arm is redundant (three joints for a
    point in the plane), and in the failing stretches the policies have let a joint run onto its
    stop and kept winding its pulley, in some runs to the pulley's pi range, for seconds.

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
