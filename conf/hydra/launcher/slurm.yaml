# Cluster multirun on Slurm through Hydra's submitit launcher: the same sweep with one more override,
#   python -m pipeline.train -m +experiment=<name> hydra/launcher=slurm [hydra.launcher.partition=<p>]
# One Slurm array task per run, each on one node with the resources below; the job runs this
# repository's Python (the one that submits, so a shared file system with .venv is assumed) and
# writes to the same sweep directory (submitit's logs in <sweep dir>/.submitit/).
defaults:
  - submitit_slurm

timeout_min: 180      # the longest run, E2E over three batteries (82 min of driving, 3 deployments), takes
                      # 30-60 min on 2 shared cores; ablation runs (40 min of driving) about 25 min
cpus_per_task: 3      # acting and training processes, plus the orchestrator and the deployments
mem_gb: 8             # three Python processes with torch (~0.5 GB each) and the page cache of the replay buffer
                      # (memory-mapped on disk in the run directory, ~1 GB at buffer_size 1e6)
gpus_per_node: null   # CPU only: the networks are small, the updates run on the CPU as on the car
tasks_per_node: 1
nodes: 1
partition: null       # your cluster's partition (null: its default)
array_parallelism: 64 # runs at a time
max_num_timeout: 0    # no automatic resubmission (resume=<run dir> continues a run by hand)
