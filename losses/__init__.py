"""SAC: the networks (``networks.py``), the loss (``sac.py``: TorchRL's ``SACLoss``), its gradients written out
by hand (``sac_grads.py``), one update (``updater.py``), and :func:`make_sac`, which builds them from ``sac:``."""
from __future__ import annotations

from losses.config import SACConfig


def make_sac(cfg: SACConfig, obs_dim: int, act_dim: int = 2):
    """(actor, loss, updater) of ``cfg``: the networks, the loss over them and its optimizer."""
    # imported here: ``losses.config``, which the commands' input checks read, must not pull in torch (seconds)
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss
    from losses.updater import SACUpdater

    actor, qnet = make_actor_critic(obs_dim, act_dim, tuple(cfg.hidden), cfg.activation)
    loss = FastSACLoss(actor, qnet, gamma=cfg.gamma, alpha_init=cfg.alpha_init, target_entropy=cfg.target_entropy,
                       activation=cfg.activation)
    return actor, loss, SACUpdater(loss, lr=cfg.lr, tau=cfg.tau, mode=cfg.update, compile=cfg.compile)
