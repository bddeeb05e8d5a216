"""The SAC learner's processes: the trainer (``trainer.py``), the async orchestrator that runs it
beside the acting process (``orchestrator.py``), the one-process ablation (``single_process.py``),
checkpoints (``checkpoint.py``) and the learner's config (``config.py``). Import from the modules: the input checks
of the commands read ``config`` and ``checkpoint`` without the processes' torch stack."""
