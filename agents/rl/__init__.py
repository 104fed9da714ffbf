"""Reinforcement-learning baselines (stable-baselines3): training, configuration and agents.

``agents.rl.train`` trains PPO, SAC or TD3 from the RL track's rl-zoo recipes in ``hyperparams/``;
``agents.rl.tune`` searches them with rl-zoo's optuna; ``agents.rl.policy`` loads a trained model as
an agent (``agents.make("sac", path=...)``).
"""
