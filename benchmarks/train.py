"""Async-SAC training speed: updates/s, env steps/s and UTD while acting and training run.

    python -m benchmarks.train --json                       # run_async, the racing env (default train config), 30 s
    python -m benchmarks.train --json --env tests.test_async_plumbing:make_toy_env
    python -m benchmarks.train --json --mode sync           # the one-process ablation
    python -m benchmarks.train --json --realtime            # no back-pressure
    python -m benchmarks.train --loss-options [--json]      # SAC update speed options side by side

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
def bench_loss_options(modes=None, n: int = 100, rounds: int = 3, batch: int = 256,
                       obs_dim: int = 129, act_dim: int = 2, seed: int = 0) -> dict:
    """updates/s of each SACUpdater mode (median over interleaved rounds) + correctness.

    Correctness: on one fixed batch and seed, the mode's loss values vs plain SACLoss.forward
    (max relative difference over loss_actor / loss_qvalue / loss_alpha / entropy).
    """
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors
    from losses.updater import MODES, SACUpdater
    from tests.batches import random_batch

    torch.set_num_threads(1)
    torch.set_flush_denormal(True)  # as in the trainer
    modes = list(modes or MODES)
    td = random_batch(batch, obs_dim, act_dim, seed=seed)
    bt = batch_tensors(td)
    ups, res = {}, {}
    for mode in modes:
        torch.manual_seed(seed)
        actor, qnet = make_actor_critic(obs_dim, act_dim)
        loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=0.7)
        # correctness on the initial parameters
        torch.manual_seed(seed + 1)
        ref = loss(td.clone())
        ref_v = [float(ref[k].detach()) for k in ("loss_actor", "loss_qvalue", "loss_alpha", "entropy")]
        up = SACUpdater(loss, mode=mode)
        torch.manual_seed(seed + 1)
        with up._autocast():
            if mode.startswith("fast"):
                out = up._fn(*bt)
                got = [float(out[i].detach()) for i in (1, 2, 3, 5)]
            else:
                out = loss(td.clone())
                got = [float(out[k].detach()) for k in ("loss_actor", "loss_qvalue", "loss_alpha",
                                                         "entropy")]
        rel = max(abs(a - b) / max(abs(b), 1e-3) for a, b in zip(got, ref_v))
        b = bt if mode.startswith("fast") else td
        t0 = time.perf_counter()
        up.step(b)  # first step (compiles for *_compile modes)
        first = time.perf_counter() - t0
        for _ in range(5):
            up.step(b)
        ups[mode] = up
        res[mode] = {"rel_diff_vs_sacloss": rel, "first_step_s": first, "rates": []}
    for _ in range(rounds):  # interleave: the machine is shared and noisy
        for mode in modes:
            b = bt if mode.startswith("fast") else td
            t0 = time.perf_counter()
            for _ in range(n):
                ups[mode].step(b)
            res[mode]["rates"].append(n / (time.perf_counter() - t0))
    for mode in modes:
        r = res[mode]
        r["updates_per_s"] = statistics.median(r["rates"])
        r["rates"] = [round(x, 1) for x in r["rates"]]
    return res


# ----------------------------------------------------------------------------------------------
# end-to-end
# ----------------------------------------------------------------------------------------------
def run(env: str, seconds: float, mode: str, realtime: bool, loss_mode: str, env_kwargs: dict,
        run_dir: Path | None, warmup: int) -> dict:
    from pipeline.learner import LearnerConfig, run_async, run_sync

    factory = resolve(env)
    cfg = LearnerConfig(realtime=realtime, loss_mode=loss_mode, buffer_size=200_000,
                        warmup_frames=warmup, log_every_s=5.0, checkpoint_every_s=1e9,
                        save_buffer_every_s=0)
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
        "utd": s["utd"], "measure_s": s.get("measure_s"), "mode": mode, "realtime": realtime,
        "loss_mode": loss_mode, "env": env, "env_steps": s["env_steps"], "updates": s["updates"],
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
    ap.add_argument("--loss-mode", default="fast_bf16")
    ap.add_argument("--warmup", type=int, default=1000, help="frames before the first update")
    ap.add_argument("--run-dir", type=Path, default=None, help="keep the run here (default: temp)")
    ap.add_argument("--loss-options", action="store_true", help="benchmark SAC update options")
    ap.add_argument("--modes", default=None, help="comma list for --loss-options")
    ap.add_argument("--n", type=int, default=100, help="updates per round (--loss-options)")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if not args.json:
        logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")

    if args.loss_options:
        res = bench_loss_options(args.modes.split(",") if args.modes else None, n=args.n,
                                 rounds=args.rounds)
        if args.json:
            print(json.dumps(res))
        else:
            print(f"{'mode':20s} {'updates/s':>10s} {'rounds':>24s} {'1st step s':>10s} {'rel diff':>9s}")
            for m, r in res.items():
                print(f"{m:20s} {r['updates_per_s']:10.1f} {str(r['rates']):>24s} "
                      f"{r['first_step_s']:10.2f} {r['rel_diff_vs_sacloss']:9.1e}")
        return
    env_kwargs = json.loads(args.env_kwargs)
    if args.env == DEFAULT_ENV and "cfg" not in env_kwargs:
        from hydra import compose, initialize_config_dir
        from omegaconf import OmegaConf

        from rl_env.factory import CONF_DIR

        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            env_kwargs["cfg"] = OmegaConf.to_container(compose("train"), resolve=True)
    out = run(args.env, args.seconds, args.mode, args.realtime, args.loss_mode, env_kwargs, args.run_dir, args.warmup)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")


if __name__ == "__main__":
    sys.exit(main())
