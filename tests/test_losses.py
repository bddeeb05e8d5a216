"""losses/: the networks' activation, the hand-written update against SACLoss + autograd for every activation,
the compiled update against the eager one, the target entropy, :func:`losses.make_sac` from conf/train.yaml,
and the errors of unknown ``sac`` values. All on the synthetic batch of tests/batches.py, CPU, seconds."""
from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from torch import nn

OBS_DIM, ACT_DIM = 129, 2
HIDDEN = (256, 256)  # sac.hidden of conf/train.yaml
NAMES = ("loss_actor", "loss_qvalue", "loss_alpha", "alpha", "entropy")


@pytest.fixture(scope="module")
def sac_node():
    """The ``sac`` node of conf/train.yaml (composed once per module: Hydra takes ~1 s)."""
    from rl_env.factory import default_config

    return default_config()["sac"]


def _activation_types(module: nn.Module) -> set[type]:
    return {type(m) for m in module.modules()
            if type(m).__module__.startswith("torch.nn.modules.activation")}


# ----------------------------------------------------------------------------------------------
# (a) the networks use sac.activation
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name, cls", [("elu", nn.ELU), ("tanh", nn.Tanh)])
def test_networks_use_the_activation(name, cls):
    from losses.networks import make_actor, make_actor_critic, make_qnet

    nets = (make_actor(OBS_DIM, ACT_DIM, HIDDEN, name), make_qnet(OBS_DIM, ACT_DIM, HIDDEN, name),
            *make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN, name))
    for net in nets:
        acts = [m for m in net.modules() if isinstance(m, cls)]
        assert len(acts) == len(HIDDEN), net          # one after each hidden layer
        assert _activation_types(net) == {cls}, _activation_types(net)
        assert not any(isinstance(m, nn.ReLU) for m in net.modules())
    # the default is still ReLU
    assert _activation_types(make_qnet(OBS_DIM, ACT_DIM, HIDDEN)) == {nn.ReLU}


# ----------------------------------------------------------------------------------------------
# (b) the hand-written update's losses and gradients equal SACLoss.forward + autograd
# ----------------------------------------------------------------------------------------------
def _sacloss_and_grads(loss, td, seed=1):
    """SACLoss.forward on ``td`` and the autograd gradients of its total, per trainable tensor."""
    params = [p for p in loss.parameters() if p.requires_grad]
    for p in params:
        p.grad = None
    torch.manual_seed(seed)
    ref = loss(td.clone())
    (ref["loss_actor"] + ref["loss_qvalue"] + ref["loss_alpha"]).backward()
    grads = [p.grad.clone() for p in params]
    for p in params:
        p.grad = None
    return ref, params, grads


def _rel(a, b):
    return float((a - b).norm() / b.norm().clamp_min(1e-12))


def _assert_like_sacloss(out, ref, params, g_ref, rtol: float, gtol: float, tag=None):
    """SACGrads' losses (``out``) and the ``.grad`` it wrote against SACLoss's losses and autograd's gradients."""
    for k, v in zip(NAMES, out[1:]):
        assert torch.allclose(v, ref[k].detach(), rtol=rtol, atol=rtol), (tag, k, float(v), float(ref[k]))
    for gr, p in zip(g_ref, params):
        assert p.grad is not None and p.grad.shape == gr.shape and p.grad.dtype == torch.float32
        assert _rel(p.grad, gr) < gtol, (tag, p.shape, _rel(p.grad, gr))


@pytest.mark.parametrize("activation", ["relu", "elu", "tanh", "leaky_relu", "silu", "gelu"])
def test_hand_written_update_matches_sacloss(activation):
    """SACGrads in fp32 equals TorchRL's SACLoss.forward + backward on a fixed batch: the same
    random-number use, the same losses and the same gradient of every trainable tensor; its bf16
    path (the production one) within bf16 rounding of them."""
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.sac_grads import SACGrads
    from tests.batches import random_batch

    torch.manual_seed(0)
    actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN, activation)
    loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7, activation=activation)
    td = random_batch(256)
    ref, params, g_ref = _sacloss_and_grads(loss, td)
    # bf16: 2^-8 per rounding, through a chain of matmuls: ~5 % on the first layer's gradient (measured)
    for dtype, rtol, gtol in ((None, 1e-5, 1e-4), (torch.bfloat16, 2e-2, 1e-1)):
        torch.manual_seed(1)
        out = SACGrads(loss, dtype)(*batch_tensors(td))
        _assert_like_sacloss(out, ref, params, g_ref, rtol, gtol, dtype)


@pytest.mark.parametrize("obs_dim, act_dim, hidden, activation",
                         [(7, 3, (32,), "silu"), (9, 1, (16, 24, 8), "gelu"), (5, 4, (16, 8), "elu")])
def test_hand_written_update_matches_sacloss_any_shape(obs_dim, act_dim, hidden, activation):
    """The same equality in fp32 for other observation and action sizes and other depths (a car with another
    state estimate, another network), not only the default 129 / 2 / 2 x 256."""
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.sac_grads import SACGrads
    from tests.batches import random_batch

    torch.manual_seed(0)
    actor, qnet = make_actor_critic(obs_dim, act_dim, hidden, activation)
    loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7, activation=activation)
    td = random_batch(32, obs_dim, act_dim)
    ref, params, g_ref = _sacloss_and_grads(loss, td)
    torch.manual_seed(1)
    out = SACGrads(loss, None)(*batch_tensors(td))
    _assert_like_sacloss(out, ref, params, g_ref, 1e-5, 1e-4)


def test_compiled_update_matches_sacloss():
    """sac.compile: the torch.compile'd update (bf16) gives SACLoss's losses and gradients within the bf16
    tolerance of the eager one (inductor rounds its fused intermediates less often than eager bf16 does)."""
    from losses.config import cxx_compiler
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.sac_grads import SACGrads
    from tests.batches import random_batch

    if cxx_compiler() is None:
        pytest.skip("no C++ compiler for torch.compile")
    torch.manual_seed(0)
    actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN)
    loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7)
    td = random_batch(64)
    ref, params, g_ref = _sacloss_and_grads(loss, td)
    torch.manual_seed(1)
    out = SACGrads(loss, torch.bfloat16, compile=True)(*batch_tensors(td))
    _assert_like_sacloss(out, ref, params, g_ref, 2e-2, 1e-1)


@pytest.mark.parametrize("amsgrad", [False, True])
def test_updater_adam_is_torch_adam(amsgrad):
    """The fast update's Adam step (torch's fused kernel on cached state lists) leaves the same parameters and
    optimizer state as ``torch.optim.Adam(fused=True).step()``, also after a resume (``load_state_dict``) and a
    change of the learning rate; an optimizer it was not written for (AMSGrad) keeps ``Optimizer.step``."""
    import copy

    from torchrl.objectives import SoftUpdate

    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.sac_grads import SACGrads
    from losses.updater import SACUpdater, fast_dtype
    from tests.batches import random_batch

    def make():
        torch.manual_seed(0)
        actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN)
        return FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7)

    batches = [batch_tensors(random_batch(64, seed=i)) for i in range(5)]
    loss_ref, loss = make(), make()
    grads = SACGrads(loss_ref, fast_dtype())  # what SACUpdater uses on this machine
    def trainable(ls):
        return [p for n in ("actor_network_params", "qvalue_network_params")
                for p in getattr(ls, n).values(True, True)] + [ls.log_alpha]

    params_ref = trainable(loss_ref)
    opt_ref = torch.optim.Adam(params_ref, lr=3e-4, fused=True, amsgrad=amsgrad)
    soft_ref = SoftUpdate(loss_ref, tau=0.005)
    up = SACUpdater(loss, lr=3e-4, tau=0.005)
    up.optimizers[0].param_groups[0]["amsgrad"] = amsgrad
    for i, b in enumerate(batches):
        if i == 2:  # a resume: the state is replaced by a copy of itself
            up.load_state_dict(copy.deepcopy(up.state_dict()))
        if i == 3:  # a new learning rate, as a scheduler would set it
            for opt in (opt_ref, up.optimizers[0]):
                opt.param_groups[0]["lr"] = 1e-4
        torch.manual_seed(i)
        grads(*b)
        opt_ref.step()
        soft_ref.step()
        torch.manual_seed(i)
        up.step(b)
    for p, q in zip(trainable(loss), params_ref):
        assert torch.equal(p, q)
    sd, sd_ref = up.optimizers[0].state_dict()["state"], opt_ref.state_dict()["state"]
    for k in sd_ref:
        for name in ("step", "exp_avg", "exp_avg_sq") + (("max_exp_avg_sq",) if amsgrad else ()):
            assert torch.equal(sd[k][name], sd_ref[k][name]), (k, name)


@pytest.mark.parametrize("mode", ["fast_bf16", "torchrl"])
def test_critic_only_updates_leave_the_actor_and_alpha_then_start_their_adam_afresh(mode):
    """``sac.critic_warmup_updates``: critic-only updates change the critics and nothing of the actor or the
    entropy coefficient; the first full update after them moves the actor as a fresh Adam's first step does
    (each element by the learning rate), not with the bias correction of the steps it sat out."""
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.updater import SACUpdater
    from tests.batches import random_batch

    torch.manual_seed(0)
    actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN)
    loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7)
    lr = 1e-3
    up = SACUpdater(loss, lr=lr, tau=0.005, mode=mode)

    def snap(name):
        return [p.detach().clone() for p in getattr(loss, name).values(True, True)]

    actor0, critic0, alpha0 = snap("actor_network_params"), snap("qvalue_network_params"), loss.log_alpha.detach().clone()
    for i in range(4):
        b = random_batch(64, seed=i)
        up.step(b if mode == "torchrl" else batch_tensors(b), critic_only=True)
    assert all(torch.equal(p, q) for p, q in zip(snap("actor_network_params"), actor0))
    assert torch.equal(loss.log_alpha, alpha0)
    assert not all(torch.equal(p, q) for p, q in zip(snap("qvalue_network_params"), critic0))
    b = random_batch(64, seed=9)
    up.step(b if mode == "torchrl" else batch_tensors(b))
    moved = torch.cat([(p - q).abs().flatten() for p, q in zip(snap("actor_network_params"), actor0)])
    assert moved.max() <= lr * 1.001 and torch.median(moved[moved > 0]) > 0.9 * lr
    assert abs(float(loss.log_alpha.detach() - alpha0)) == pytest.approx(lr, rel=1e-3)


# ----------------------------------------------------------------------------------------------
# (c) sac.target_entropy reaches TorchRL's loss
# ----------------------------------------------------------------------------------------------
def test_target_entropy_reaches_the_loss():
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.sac_grads import SACGrads
    from tests.batches import random_batch

    td = random_batch(256)
    out = {}
    for te in ("auto", -1.5):
        torch.manual_seed(0)
        actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN)
        loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7, target_entropy=te)
        torch.manual_seed(1)
        ref = loss(td.clone())
        torch.manual_seed(1)
        fast = SACGrads(loss, None)(*batch_tensors(td))
        out[te] = (float(loss.target_entropy), ref, fast)
    assert out["auto"][0] == -float(ACT_DIM)      # "auto" = -dim(action)
    assert out[-1.5][0] == -1.5
    # same networks, same samples: loss_alpha = -log(alpha) * (log_prob + target_entropy) moves by
    # -log(0.7) * (-1.5 - (-2)); everything else stays
    want = -math.log(0.7) * 0.5
    for i, get in ((1, lambda r: r["loss_alpha"]), (2, lambda f: f[3])):
        a, b = get(out["auto"][i]).detach(), get(out[-1.5][i]).detach()
        assert not torch.allclose(a, b)
        assert torch.allclose(b - a, torch.tensor(want), rtol=1e-4, atol=1e-6), (float(b - a), want)
    for k in ("loss_actor", "loss_qvalue", "entropy"):
        assert torch.equal(out["auto"][1][k], out[-1.5][1][k]), k


# ----------------------------------------------------------------------------------------------
# (d) make_sac from conf/train.yaml: both production update modes step
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("update", ["fast_bf16", "torchrl"])
def test_make_sac_from_the_yaml_steps(sac_node, update):
    from losses import make_sac
    from losses.config import SACConfig
    from losses.sac import batch_tensors
    from losses.updater import SACUpdater
    from tests.batches import random_batch

    cfg = SACConfig.from_mapping(sac_node)
    assert cfg.update == "fast_bf16"  # the YAML's default
    cfg = dataclasses.replace(cfg, update=update)
    torch.manual_seed(0)
    actor, loss, updater = make_sac(cfg, OBS_DIM)
    assert updater.mode == update and updater.tau == cfg.tau
    assert all(g["lr"] == cfg.lr for o in updater.optimizers for g in o.param_groups)
    td = random_batch()
    batch = td if update == "torchrl" else batch_tensors(td)
    before = {k: v.clone() for k, v in actor.state_dict().items()}
    tgt_before = [p.clone() for p in loss.target_qvalue_network_params.values(True, True)]
    for _ in range(2):
        out = updater.step(batch)
    m = SACUpdater.metrics(out)
    assert all(math.isfinite(v) for v in dataclasses.asdict(m).values()), m
    assert m.alpha > 0
    assert any(not torch.equal(v, before[k]) for k, v in actor.state_dict().items()), "actor did not move"
    tgt = list(loss.target_qvalue_network_params.values(True, True))
    assert any(not torch.equal(a, b) for a, b in zip(tgt, tgt_before)), "target critics did not move"


# ----------------------------------------------------------------------------------------------
# (e) unknown sac values: a ValueError that names the key
# ----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("key", ["activation", "update"])
def test_unknown_sac_value_raises(sac_node, key):
    from losses import make_sac
    from losses.config import SACConfig
    from losses.updater import SACUpdater

    cfg = SACConfig.from_mapping({**sac_node, key: "no-such-value"})
    with pytest.raises(ValueError, match=rf"sac\.{key}='no-such-value'"):
        make_sac(cfg, OBS_DIM)
    if key == "update":  # the updater itself checks it
        _, loss, _ = make_sac(SACConfig.from_mapping(sac_node), OBS_DIM)
        with pytest.raises(ValueError, match=r"sac\.update='no-such-value'"):
            SACUpdater(loss, lr=cfg.lr, tau=cfg.tau, mode="no-such-value")
    else:  # and so does the loss
        from losses.networks import make_actor_critic
        from losses.sac import FastSACLoss

        actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN)
        with pytest.raises(ValueError, match=r"sac\.activation='no-such-value'"):
            FastSACLoss(actor, qnet, gamma=0.96, alpha_init=1.0, activation="no-such-value")
