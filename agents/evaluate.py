"""The evaluation loop of every agent: ``cdra_gym.evaluation`` (in the package, so that a policy
outside the repository is scored by the same code). Kept importable under this name."""

from cdra_gym.evaluation import Episode, pooled_metrics, run_episode

__all__ = ["Episode", "pooled_metrics", "run_episode"]
