"""Entry points and wiring. Every module directly in ``pipeline/`` is a command (``python -m
pipeline.<name>``); the library behind them lives in the subpackages:

- ``pipeline.runs``: one run: its config helpers, stages, run directory, the deployment protocol,
  the training run over its batteries and deployments, its figures;
- ``pipeline.learner``: the SAC processes (trainer, async orchestrator, single-process variant, checkpoints);
- ``pipeline.reporting``: sweep reports (aggregation, tables, figures).
"""
