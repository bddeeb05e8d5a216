"""SAC losses: an n-step aware SACLoss with a fast tensor path (see losses/nstep_sac.py)."""
from losses.nstep_sac import (MODES, NStepSACLoss, SACUpdater, batch_tensors,
                              check_gamma_consistency, make_actor, make_actor_critic, make_qnet)

__all__ = ["MODES", "NStepSACLoss", "SACUpdater", "batch_tensors", "check_gamma_consistency",
           "make_actor", "make_actor_critic", "make_qnet"]
