"""Async-SAC training speed: updates/s, env steps/s and UTD while acting and training run.

    python -m benchmarks.train --json                       # run_async, the racing env (default train config), 30 s
    python -m benchmarks.train --json --env tests.test_async_plumbing:make_toy_env
    python -m benchmarks.train --json --mode sync           # the one-process ablation
    python -m benchmarks.train --json --realtime            # no back-pressure
    python -m benchmarks.train --json sac.update=torchrl    # Hydra overrides of conf/train.yaml
    python -m benchmarks.train --loss-options [--json]      # SAC update speed options side by side (+ SB3)
    python -m benchmarks.train --loss-options --modes fast_bf16_eager --profile   # where the time goes

The learner's config is conf/train.yaml's (``rl_env.factory.default_config`` with the overrides on the
command line; ``--loss-mode`` is ``sac.update``, ``--warmup`` ``sac.warmup_frames``, ``--realtime``
``realtime=true``); the racing env gets the same config. ``--loss-options`` measures the production
update modes (``losses/updater.py``) beside the benchmark-only options of ``benchmarks/loss_options.py``.

``--env`` is a dotted path ``module:function``; the function is called in the acting process as
``fn(counters=..., **env_kwargs)`` (``--env-kwargs '{"step_sleep": 0.1}'``) and returns a TorchRL
env. Rates are measured over the training phase (after the buffer warm-up, first second
dropped). Each process uses one thread.
"""
from __future__ import annotations

import argparse
import importlib
import json
import logging
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("RL_LOGGING_LEVEL", "WARNING")  # torchrl logs INFO to stdout (also in workers)
os.environ.setdefault("RL_WARNINGS", "False")

import torch  # noqa: E402

DEFAULT_ENV = "collectors.env_factory:make_env"  # the racing env of conf/train.yaml


def resolve(dotted: str):
    mod, _, name = dotted.partition(":")
    if not name:
        mod, _, name = dotted.rpartition(".")
    return getattr(importlib.import_module(mod), name)


# ----------------------------------------------------------------------------------------------
# loss speed options
# ----------------------------------------------------------------------------------------------
def sb3_installed() -> bool:
    import importlib.util

    return importlib.util.find_spec("stable_baselines3") is not None


class _SB3Step:
    """``step(batch)`` = one gradient step of Stable-Baselines3's ``SAC.train`` (the batch argument is
    ignored: SB3 samples its own from its replay buffer, part of what its ``train()`` costs)."""

    def __init__(self, model):
        self.model = model

    def step(self, _batch) -> None:
        self.model.train(gradient_steps=1, batch_size=self.model.batch_size)


def sb3_updater(sac, obs_dim: int, act_dim: int, seed: int) -> tuple[_SB3Step, dict]:
    """SB3's SAC with this project's sizes (2 x hidden, batch, lr, gamma, tau, entropy tuning), its buffer
    filled with 10,000 random transitions, one thread."""
    import gymnasium as gym
    import numpy as np
    from stable_baselines3 import SAC

    class Dummy(gym.Env):
        observation_space = gym.spaces.Box(-np.inf, np.inf, (obs_dim,), np.float32)
        action_space = gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32)

        def reset(self, *, seed=None, options=None):
            return np.zeros(obs_dim, np.float32), {}

    model = SAC("MlpPolicy", Dummy(), learning_rate=sac.lr, buffer_size=10_000, batch_size=sac.batch_size,
                tau=sac.tau, gamma=sac.gamma, ent_coef=f"auto_{sac.alpha_init}", learning_starts=0,
                policy_kwargs={"net_arch": list(sac.hidden)}, seed=seed, device="cpu")
    rng = np.random.default_rng(seed)
    for _ in range(10_000):
        model.replay_buffer.add(rng.standard_normal((1, obs_dim)).astype(np.float32),
                                rng.standard_normal((1, obs_dim)).astype(np.float32),
                                rng.uniform(-1, 1, (1, act_dim)).astype(np.float32), rng.standard_normal(1),
                                np.array([rng.random() < 0.1]), [{}])
    model._setup_learn(total_timesteps=1)  # the logger that train() records into
    up = _SB3Step(model)
    t0 = time.perf_counter()
    up.step(None)
    first = time.perf_counter() - t0
    for _ in range(5):
        up.step(None)
    return up, {"rel_diff_vs_sacloss": None, "first_step_s": first, "rates": []}


def bench_loss_options(modes=None, n: int = 100, rounds: int = 3, obs_dim: int = 129, act_dim: int = 2,
                       seed: int = 0, overrides=(), alpha_init: float = 0.7, profile: bool = False) -> dict:
    """updates/s of each update mode (median over interleaved rounds) + correctness.

    Modes: ``benchmarks.loss_options.ALL_MODES`` (the two production modes of ``SACUpdater`` and the
    benchmark-only options), networks, batch size, gamma, lr, tau and target entropy from conf/train.yaml's
    ``sac`` (with ``overrides``); ``alpha_init`` 0.7 instead of the YAML's 1.0, so that ``loss_alpha``
    (= -log alpha * (...)) is not 0 in the correctness check.
    Correctness: on one fixed batch and seed, the mode's loss values vs plain SACLoss.forward
    (max relative difference over loss_actor / loss_qvalue / loss_alpha / entropy).
    With Stable-Baselines3 installed (the ``test`` extra) an ``sb3`` arm is added: its SAC's own ``train()``
    on the same network sizes and settings, sampling each batch from its replay buffer as it does (no
    correctness check: another implementation).
    """
    import dataclasses

    from benchmarks.loss_options import ALL_MODES, arithmetic_reference, is_fast, loss_outputs, make_updater
    from losses.config import SACConfig
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from rl_env.factory import default_config
    from tests.batches import random_batch

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as in the trainer
    sac = dataclasses.replace(SACConfig.from_mapping(default_config(list(overrides))["sac"]), alpha_init=alpha_init)
    modes = list(modes or (ALL_MODES + (("sb3",) if sb3_installed() else ())))
    td = random_batch(sac.batch_size, obs_dim, act_dim, seed=seed, gamma=sac.gamma)
    bt = batch_tensors(td)
    ups, res = {}, {}
    for mode in modes:
        if mode == "sb3":
            ups[mode], res[mode] = sb3_updater(sac, obs_dim, act_dim, seed)
            continue
        torch.manual_seed(seed)
        actor, qnet = make_actor_critic(obs_dim, act_dim, sac.hidden, sac.activation)
        loss = FastSACLoss(actor, qnet, gamma=sac.gamma, alpha_init=sac.alpha_init,
                           target_entropy=sac.target_entropy, activation=sac.activation)
        # correctness on the initial parameters
        torch.manual_seed(seed + 1)
        ref = loss(td.clone())
        ref_v = [float(ref[k].detach()) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "entropy")]
        up = make_updater(loss, lr=sac.lr, tau=sac.tau, mode=mode, compile=sac.compile)
        torch.manual_seed(seed + 1)
        out = loss_outputs(up, td.clone())
        if is_fast(mode):
            got = [float(out[i].detach()) for i in (1, 2, 3, 5)]
        else:
            got = [float(out[k].detach()) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "entropy")]
        rel = max(abs(a - b) / max(abs(b), 1e-3) for a, b in zip(got, ref_v))
        b = bt if is_fast(mode) else td
        t0 = time.perf_counter()
        up.step(b)  # first step (compiles for *_compile modes)
        first = time.perf_counter() - t0
        for _ in range(5):
            up.step(b)
        ups[mode] = up
        res[mode] = {"rel_diff_vs_sacloss": rel, "first_step_s": first, "rates": []}
    for _ in range(rounds):  # interleave: the machine is shared and noisy
        for mode in modes:
            b = bt if is_fast(mode) else td
            t0 = time.perf_counter()
            for _ in range(n):
                ups[mode].step(b)
            res[mode]["rates"].append(n / (time.perf_counter() - t0))
    if profile:  # where each mode's time goes: torch.profiler over n updates, the top operators by own time
        from torch.profiler import ProfilerActivity
        from torch.profiler import profile as torch_profile

        for mode in modes:
            b = bt if is_fast(mode) else td
            if mode == "fast_bf16" and sac.compile:
                # profile the same graph built without cpp_wrapper and with inductor's kernel profile, so that
                # its matmuls and each of its fused loops are rows of the table (inside cpp_wrapper they are not)
                import torch._inductor.config as inductor_config

                with inductor_config.patch({"cpp.enable_kernel_profile": True}):
                    grads = ups[mode].grads
                    grads._fn = torch.compile(grads._compute, dynamic=False)
                    ups[mode].step(b)
            with torch_profile(activities=[ProfilerActivity.CPU]) as prof:
                for _ in range(n):
                    ups[mode].step(b)
            res[mode]["profile"] = prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=25,
                                                             max_name_column_width=48)
    for mode in modes:
        r = res[mode]
        r["updates_per_s"] = statistics.median(r["rates"])
        r["rates"] = [round(x, 1) for x in r["rates"]]
    if "sb3" in res:  # the ratio of medians of the same interleaved rounds
        for mode in modes:
            res[mode]["x_sb3"] = res[mode]["updates_per_s"] / res["sb3"]["updates_per_s"]
    res["reference"] = arithmetic_reference(obs_dim, act_dim, tuple(sac.hidden), sac.batch_size)
    return res


# ----------------------------------------------------------------------------------------------
# end-to-end
# ----------------------------------------------------------------------------------------------
def run_config(realtime: bool, loss_mode: str, warmup: int, overrides=()) -> dict:
    """The train config of the benchmark: conf/train.yaml with a 200k buffer and the options, then ``overrides``."""
    from rl_env.factory import default_config

    return default_config(["sac.buffer_size=200000", f"sac.warmup_frames={warmup}", f"sac.update={loss_mode}",
                           f"realtime={str(realtime).lower()}", *overrides])


def run(env: str, seconds: float, mode: str, realtime: bool, loss_mode: str, env_kwargs: dict,
        run_dir: Path | None, warmup: int, overrides=()) -> dict:
    from pipeline.learner.config import LearnerConfig
    from pipeline.learner.orchestrator import run_async
    from pipeline.learner.single_process import run_sync
    from rl_env.factory import rl_config

    factory = resolve(env)
    train_cfg = run_config(realtime, loss_mode, warmup, overrides)
    if env == DEFAULT_ENV and "cfg" not in env_kwargs:
        env_kwargs = {**env_kwargs, "cfg": train_cfg}  # the racing env drives the same config
    cfg = LearnerConfig.from_run_config(train_cfg, obs_dim=rl_config(train_cfg).obs_size, log_every_s=5.0,
                                        ).replace(checkpoint_every_s=1e9)
    tmp = None
    if run_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="bench_train_")
        run_dir = Path(tmp.name)
    t0 = time.monotonic()
    if mode == "async":
        s = run_async(factory, run_dir, cfg=cfg, env_kwargs=env_kwargs, max_wall_s=seconds)
    else:
        s = run_sync(factory, run_dir, cfg=cfg, env_kwargs=env_kwargs, max_wall_s=seconds)
    out = {
        "updates_per_s": s["updates_per_s"], "env_steps_per_s": s["env_steps_per_s"],
        "utd": s["utd"], "measure_s": s.get("measure_s"), "mode": mode, "realtime": cfg.realtime,
        "loss_mode": cfg.sac.update, "env": env, "env_steps": s["env_steps"], "updates": s["updates"],
        "syncs": s.get("syncs"), "sync_ms_mean": s.get("sync_ms_mean"),
        "trainer_died": s.get("trainer_died"), "wall_s": time.monotonic() - t0,
        "update_ms": s["metrics"].get("update_ms"), "sample_ms": s["metrics"].get("sample_ms"),
    }
    if tmp is not None:
        tmp.cleanup()
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--env", default=DEFAULT_ENV, help="env factory, module:function")
    ap.add_argument("--env-kwargs", default="{}", help="JSON dict passed to the env factory")
    ap.add_argument("--seconds", type=float, default=30.0, help="wall-clock budget of the run")
    ap.add_argument("--mode", choices=("async", "sync"), default="async")
    ap.add_argument("--realtime", action="store_true", help="no back-pressure, wall-clock sync")
    ap.add_argument("--loss-mode", default="fast_bf16", help="sac.update (fast_bf16, torchrl)")
    ap.add_argument("--warmup", type=int, default=1000, help="frames before the first update (sac.warmup_frames)")
    ap.add_argument("--run-dir", type=Path, default=None, help="keep the run here (default: temp)")
    ap.add_argument("--loss-options", action="store_true", help="benchmark SAC update options")
    ap.add_argument("--modes", default=None, help="comma list for --loss-options")
    ap.add_argument("--n", type=int, default=100, help="updates per round (--loss-options)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--profile", action="store_true", help="--loss-options: print each mode's top operators")
    ap.add_argument("overrides", nargs="*", help="Hydra overrides of conf/train.yaml, e.g. sac.hidden=[128,128]")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not args.json:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")

    if args.loss_options:
        res = bench_loss_options(args.modes.split(",") if args.modes else None, n=args.n,
                                 rounds=args.rounds, overrides=args.overrides, profile=args.profile)
        if args.json:
            print(json.dumps(res))
        else:
            print(f"{'mode':20s} {'updates/s':>10s} {'x SB3':>6s} {'1st step s':>10s} {'rel diff':>9s}  rounds")
            ref = res.pop("reference")
            for m, r in res.items():
                rel = "—" if r["rel_diff_vs_sacloss"] is None else f"{r['rel_diff_vs_sacloss']:9.1e}"
                x = f"{r['x_sb3']:6.2f}" if "x_sb3" in r else f"{'—':>6s}"
                print(f"{m:20s} {r['updates_per_s']:10.1f} {x} {r['first_step_s']:10.2f} {rel:>9s}  {r['rates']}")
            for m, r in res.items():
                if "profile" in r:
                    print(f"\n{m}: per {args.n} updates\n{r['profile']}")
            print(f"arithmetic limit: {ref['gflop_per_update']:.3f} GFLOP/update; " + ", ".join(
                f"{d} {s} {ref[f'{d}_{s}_gflops']:.0f} GFLOP/s = {ref[f'{d}_{s}_limit_updates_per_s']:.0f} updates/s"
                for d in ("fp32", "bf16") for s in ("layer", "peak")))
        return
    env_kwargs = json.loads(args.env_kwargs)
    out = run(args.env, args.seconds, args.mode, args.realtime, args.loss_mode, env_kwargs, args.run_dir, args.warmup,
              args.overrides)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")


if __name__ == "__main__":
    sys.exit(main())
