# Local multirun (python -m pipeline.train -m ...): Hydra's joblib launcher, as many runs at a time as
# the CPUs allow. Each training run keeps two processes busy (acting and training, the orchestrator
# mostly sleeps), so n_jobs = usable cores // 2, at least 1 (1 on a 2-core machine: one run at a time).
# Override with hydra.launcher.n_jobs=<n>.
defaults:
  - joblib

n_jobs: ${parallel_runs:2}
