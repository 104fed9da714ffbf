"""Scripts that run agents on envs and write tables and plots to docs/. Nothing imports this package."""
