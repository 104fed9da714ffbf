"""The interface every controller implements (do-mpc's make_step, SB3's predict): the ``Agent``
protocol of ``cdra_gym.evaluation``, where the leaderboard's protocol lives."""

from cdra_gym.evaluation import Agent

__all__ = ["Agent"]
