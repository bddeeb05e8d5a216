"""The SAC learner's processes: the trainer (``trainer.py``), the async orchestrator that runs it
beside the acting process (``orchestrator.py``), the one-process ablation (``single_process.py``),
checkpoints (``checkpoint.py``) and the learner's config (``config.py``)."""
from pipeline.learner.checkpoint import CHECKPOINT_NAME, load_checkpoint
from pipeline.learner.config import AlgoConfig, LearnerConfig
from pipeline.learner.orchestrator import run_async
from pipeline.learner.single_process import run_sync

__all__ = ["CHECKPOINT_NAME", "AlgoConfig", "LearnerConfig", "load_checkpoint", "run_async", "run_sync"]
