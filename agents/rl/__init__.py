"""Reinforcement-learning baselines (stable-baselines3): training, configuration and agents.

``agents.rl.train`` trains PPO, SAC or TD3 from ``hyperparams.yaml``; ``agents.rl.policy`` loads a
trained model as an agent (``agents.make("sac", path=...)``).
"""
