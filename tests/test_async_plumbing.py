"""Async-SAC plumbing with a toy env: processes, weight sync, buffer, n-step loss, trainer death.

The toy env (:class:`ToyRacingEnv`, :func:`make_toy_env`) is test-only and has the real env's
interface (envs/rl_env.py): gymnasium.Env wrapped with ``torchrl.envs.GymWrapper``, observation
float32[129], action float32[2] in [-1, 1], reward float, ``terminated`` on failure with reward
-10, no truncation; its ``step`` calls ``counters.acting_step()`` (back-pressure + step count) and
applies zero residual while ``agent_enabled == 0``. Module-level so it pickles under spawn.
"""
from __future__ import annotations

import math
import os
import signal
import time

import gymnasium as gym
import numpy as np
import pytest
import torch

OBS_DIM, ACT_DIM = 129, 2
HIDDEN = (256, 256)  # sac.hidden of conf/train.yaml


class ToyRacingEnv(gym.Env):
    """Test-only stand-in for the racing env: a car keeping a lane with a base controller.

    State (lateral offset y, heading error psi, speed v); the base controller steers back to
    the lane, the residual (action) adds steering and speed. Leaving |y| > max_offset ends the
    episode (terminated, reward -10).
    """

    metadata = {"render_modes": []}

    def __init__(self, counters=None, seed: int = 0, step_sleep: float = 0.0,
                 max_offset: float = 1.0):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (OBS_DIM,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (ACT_DIM,), np.float32)
        self.counters = counters
        self.step_sleep = float(step_sleep)
        self.max_offset = float(max_offset)
        self._rng = np.random.default_rng(seed)
        self._feat = self._rng.standard_normal((OBS_DIM - 3, 3)).astype(np.float32)
        self._s = np.zeros(3, np.float32)

    def _obs(self):
        base = self._s.astype(np.float32)
        return np.concatenate([base, np.tanh(self._feat @ base)]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._s = np.array([self._rng.uniform(-0.3, 0.3), self._rng.uniform(-0.1, 0.1), 1.0],
                           np.float32)
        return self._obs(), {}

    def step(self, action):
        enabled = 1 if self.counters is None else self.counters.acting_step()
        if self.step_sleep:
            time.sleep(self.step_sleep)
        y, psi, _ = (float(x) for x in self._s)
        residual = np.clip(np.asarray(action, np.float32), -1.0, 1.0) * float(enabled)
        steer = float(np.clip(-0.8 * y - 1.0 * psi, -1.0, 1.0)) + 0.3 * float(residual[0])
        v = float(np.clip(1.0 + 0.5 * float(residual[1]), 0.2, 2.0))
        psi = psi + 0.2 * steer + 0.05 * float(self._rng.standard_normal())
        y = y + 0.1 * v * math.sin(psi)
        self._s = np.array([y, psi, v], np.float32)
        terminated = abs(y) > self.max_offset
        reward = -10.0 if terminated else 0.1 * v - y * y
        return self._obs(), float(reward), bool(terminated), False, {}


def make_toy_env(counters=None, seed: int = 0, step_sleep: float = 0.0, max_offset: float = 1.0):
    """Toy env factory with the real factory's calling convention (``counters=`` kwarg)."""
    from torchrl.envs import GymWrapper

    return GymWrapper(ToyRacingEnv(counters=counters, seed=seed, step_sleep=step_sleep,
                                   max_offset=max_offset))


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------
def _trajectory(rewards, terminal_at=(), obs_dim=OBS_DIM, t0=0):
    """Hand-made 1-env trajectory, shape [T]: observation[t] = t (first feature)."""
    from tensordict import TensorDict

    n = len(rewards)
    obs = torch.zeros(n + 1, obs_dim)
    obs[:, 0] = torch.arange(t0, t0 + n + 1, dtype=torch.float32)
    term = torch.zeros(n, 1, dtype=torch.bool)
    for i in terminal_at:
        term[i] = True
    return TensorDict({
        "observation": obs[:-1], "action": torch.zeros(n, ACT_DIM),
        "loc": torch.zeros(n, ACT_DIM), "scale": torch.ones(n, ACT_DIM),
        "done": torch.zeros(n, 1, dtype=torch.bool), "terminated": torch.zeros(n, 1, dtype=torch.bool),
        "next": {"observation": obs[1:], "reward": torch.tensor(rewards, dtype=torch.float32)[:, None],
                 "done": term.clone(), "terminated": term.clone(),
                 "truncated": torch.zeros(n, 1, dtype=torch.bool)},
    }, batch_size=[n])


def _write_one_by_one(rb, td):
    for i in range(td.shape[0]):  # like the collector: one frame per write
        rb.extend(td[i:i + 1])


# ----------------------------------------------------------------------------------------------
# buffer
# ----------------------------------------------------------------------------------------------
def test_write_chain_order_holdback_and_nstep(tmp_path):
    from collectors.buffer import HoldBackPassThrough, make_replay_buffer, make_write_transforms

    rb = make_replay_buffer(100, tmp_path / "buffer", make_write_transforms())
    names = [type(t).__name__ for t in rb._transform.transforms]
    assert names == ["DropKeys", "StoredAction", "HoldBackPassThrough", "MultiStepTransform"]
    # 8 frames, terminal at t=4 (episode 2 starts at t=5): held back 2 (placeholder) + 3 (n-step)
    td = _trajectory([1, 2, 3, 4, 5, 6, 7, 8], terminal_at=(4,))
    idx = [rb.extend(td[i:i + 1]).numel() for i in range(8)]
    assert idx == [0, 0, 0, 0, 0, 1, 1, 1] and len(rb) == 3
    _write_one_by_one(rb, _trajectory([9, 10, 11], t0=8))
    out = rb[:]
    assert "loc" not in out.keys() and "scale" not in out.keys()
    assert out["observation"][:, 0].tolist() == [0, 1, 2, 3, 4, 5]
    # hand-computed, gamma = 0.96: window cut at the terminal step (t=4), never across it
    assert out["steps_to_next_obs"].tolist() == [3, 3, 3, 2, 1, 3]
    assert out["next", "observation"][:, 0].tolist() == [3, 4, 5, 5, 5, 8]
    want_r = [1 + .96 * 2 + .9216 * 3, 2 + .96 * 3 + .9216 * 4, 3 + .96 * 4 + .9216 * 5,
              4 + .96 * 5, 5, 6 + .96 * 7 + .9216 * 8]
    assert torch.allclose(out["next", "reward"].squeeze(-1), torch.tensor(want_r), atol=1e-5)
    assert out["next", "terminated"].squeeze(-1).tolist() == [False, False, True, True, True, False]
    assert torch.allclose(out["gamma"], 0.96 ** out["steps_to_next_obs"].float())
    # the placeholder alone: returns None while holding, fewer frames than it got
    h = HoldBackPassThrough(2)
    assert h._inv_call(td[:2]) is None and h._inv_call(td[2:5]).shape[0] == 3


def test_the_buffer_stores_the_action_a_safety_filter_executed(tmp_path):
    """Frames that carry the env's ``stored_action`` (a safety filter changed the command) are written with it
    as their action, and the key itself is not stored; frames without one keep the policy's action."""
    from collectors.buffer import STORED_ACTION, make_replay_buffer, make_write_transforms

    rb = make_replay_buffer(100, tmp_path / "buffer", make_write_transforms(n_steps=1))
    td = _trajectory([1, 2, 3, 4], terminal_at=(3,))
    td["next", STORED_ACTION] = torch.arange(8, dtype=torch.float32).reshape(4, ACT_DIM) / 10
    _write_one_by_one(rb, td)
    _write_one_by_one(rb, _trajectory([5, 6, 7, 8], t0=4))  # no stored_action: a run without the filter
    out = rb[:]
    assert STORED_ACTION not in out["next"].keys()
    assert torch.allclose(out["action"][:4], td["next", STORED_ACTION])
    assert torch.equal(out["action"][4:], torch.zeros_like(out["action"][4:]))


def _write_and_die(buffer_dir) -> None:
    """In a child process: write a trajectory into the buffer, then die by SIGKILL (no clean exit)."""
    import os
    import signal

    from collectors.buffer import make_replay_buffer, make_write_transforms

    rb = make_replay_buffer(50, buffer_dir, make_write_transforms())
    _write_one_by_one(rb, _trajectory(list(range(20)), terminal_at=(9,), t0=1))
    os.kill(os.getpid(), signal.SIGKILL)


@pytest.mark.slow
def test_a_killed_writers_transitions_are_recovered_in_place(tmp_path):
    """The acting process is killed after writing: a resumed buffer holds every transition it wrote
    (all but those held back by the write transforms), bit for bit, and goes on writing after them;
    a half-written last row is dropped and counted."""
    import multiprocessing

    from collectors.buffer import make_replay_buffer, make_write_transforms, recover_buffer

    # observations start at t0=1: a real observation is never all zeros (the points ahead of the car)
    ref = make_replay_buffer(50, tmp_path / "ref", make_write_transforms())
    _write_one_by_one(ref, _trajectory(list(range(20)), terminal_at=(9,), t0=1))
    assert len(ref) == 15
    child = multiprocessing.get_context("spawn").Process(target=_write_and_die, args=(tmp_path / "a",))
    child.start()
    child.join(60)
    assert child.exitcode == -9
    rb = make_replay_buffer(50, tmp_path / "a", make_write_transforms(), existsok=True)
    assert recover_buffer(rb, tmp_path / "a") == (15, 0)
    assert len(rb) == 15 and rb.write_count == 15
    got, want = rb[:], ref[:]
    for k in want.keys(True, True):
        assert torch.equal(got[k], want[k]), k
    assert rb.sample(8)["observation"].shape == (8, OBS_DIM)
    _write_one_by_one(rb, _trajectory(list(range(10)), t0=30))  # goes on after the recovered rows
    assert len(rb) == 15 + 5 and torch.equal(rb[:15]["observation"], want["observation"])
    assert rb[15]["observation"][0] == 30.0
    # a torn write: the last row's observation never reached the file
    rb.storage._storage["observation"][19] = 0.0
    again = make_replay_buffer(50, tmp_path / "a", make_write_transforms(), existsok=True)
    assert recover_buffer(again, tmp_path / "a") == (19, 1)
    assert recover_buffer(make_replay_buffer(50, tmp_path / "empty", make_write_transforms()), tmp_path / "empty") == (0, 0)


# ----------------------------------------------------------------------------------------------
# loss
# ----------------------------------------------------------------------------------------------
def _const_q(loss, q_online: float, q_target: float):
    """Make every online Q-net output q_online and every target Q-net q_target."""
    with torch.no_grad():
        for params, c in ((loss.qvalue_network_params, q_online),
                          (loss.target_qvalue_network_params, q_target)):
            leaves = list(params.values(True, True))
            for p in leaves:
                p.data.zero_()
            leaves[-1].data.fill_(c)  # last layer's bias


def test_nstep_loss_target_hand_computed(tmp_path):
    from collectors.buffer import make_replay_buffer, make_write_transforms
    from losses.networks import make_actor_critic
    from losses.sac import FastSACLoss, batch_tensors, check_gamma_consistency
    from losses.sac_grads import SACGrads

    rb = make_replay_buffer(100, tmp_path / "buffer", make_write_transforms())
    _write_one_by_one(rb, _trajectory([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11], terminal_at=(4,)))
    batch = rb[:6].clone()
    torch.manual_seed(0)
    actor, qnet = make_actor_critic(OBS_DIM, ACT_DIM, HIDDEN)
    loss = FastSACLoss(actor, qnet, gamma=0.96, alpha_init=1.0)
    check_gamma_consistency(loss, batch)
    # target Q = 10, online Q = 0, alpha ~ 0 (exp(-40)): y = R_n + 0.96^k * (1 - terminated) * 10
    _const_q(loss, 0.0, 10.0)
    with torch.no_grad():
        loss.log_alpha.fill_(-40.0)
    y = torch.tensor([5.6848 + 8.84736, 8.5664 + 8.84736, 11.448, 8.8, 5.0, 20.0928 + 8.84736])
    want = 2 * (y ** 2).mean()  # two Q-nets, l2, mean over the batch
    got = loss(batch.clone())["loss_qvalue"]
    assert torch.allclose(got, want, rtol=1e-5), (got, want)
    got_fast = SACGrads(loss, None)(*batch_tensors(batch))[2]
    assert torch.allclose(got_fast, want, rtol=1e-5), (got_fast, want)
    # TorchRL's TD0 reads gamma**steps_to_next_obs from the data
    td = batch.clone()
    td["next", "state_value"] = torch.full((6, 1), 10.0)
    est = loss.value_estimator.value_estimate(td).squeeze(-1)
    assert torch.allclose(est, y, rtol=1e-5)


# ----------------------------------------------------------------------------------------------
# processes: one run (spawn start-up is the expensive part), then the trainer is killed
# ----------------------------------------------------------------------------------------------
class _Probe:
    """on_tick hook: checks weight sync while training, then kills the trainer."""

    def __init__(self, sync_checks: int = 2, kill_after_s: float = 4.0, after_kill_s: float = 3.0):
        self.initial = None
        self.sync_checks = sync_checks
        self.kill_after_s, self.after_kill_s = kill_after_s, after_kill_s
        self.checked = []          # (pushed_version, acting == pushed, acting != initial)
        self.t_train = None
        self.killed_at = None      # (time, env_steps)
        self.steps_after_kill = []

    def __call__(self, st):
        from collectors.acting import acting_policy_state

        c = st.counters
        if self.initial is None:
            self.initial = {k: v.clone() for k, v in acting_policy_state(st.collector).items()}
        if c.updates >= 10 and self.t_train is None:
            self.t_train = time.monotonic()
            self.v_trained = st.weights.version  # >= 1 publication of trained weights
        if (self.killed_at is None and self.t_train is not None
                and st.pushed_version > self.v_trained and len(self.checked) < self.sync_checks
                and (not self.checked or st.pushed_version > self.checked[-1][0])):
            acting = acting_policy_state(st.collector)
            pushed = st.last_pushed.flatten_keys(".")
            same = all(torch.equal(acting[k], pushed[k]) for k in acting)
            moved = any(not torch.equal(acting[k], self.initial[k]) for k in acting)
            self.checked.append((st.pushed_version, same, moved))
        now = time.monotonic()
        if (self.killed_at is None and self.t_train is not None
                and now - self.t_train > self.kill_after_s and len(self.checked) >= self.sync_checks):
            os.kill(st.trainer.pid, signal.SIGKILL)
            self.killed_at = (now, c.env_steps)
        if self.killed_at is not None and st.trainer_dead:
            self.steps_after_kill.append((now, c.env_steps, c.agent_enabled))
            if now - self.killed_at[0] > self.after_kill_s:
                c.request_stop()  # ends the run (the orchestrator then shuts down)


def _learner_cfg(overrides=(), **plumbing):
    """The learner config of conf/train.yaml (with Hydra ``overrides``) for the toy env; checkpoints
    only at exit; ``plumbing`` overrides the process constants."""
    from pipeline.learner.config import LearnerConfig
    from rl_env.factory import default_config

    cfg = LearnerConfig.from_run_config(default_config(list(overrides)), obs_dim=OBS_DIM, **plumbing)
    return cfg.replace(checkpoint_every_s=1e9)


@pytest.fixture(scope="module")
def async_run(tmp_path_factory):
    from pipeline.learner.orchestrator import run_async

    run_dir = tmp_path_factory.mktemp("async_run")
    cfg = _learner_cfg(["sac.buffer_size=20000", "sac.warmup_frames=256"], metrics_every_updates=20,
                       publish_every_updates=4, log_every_s=1e9)
    probe = _Probe()
    t0 = time.monotonic()
    summary = run_async(make_toy_env, run_dir, cfg=cfg, max_wall_s=40.0, on_tick=probe)
    return summary, probe, run_dir, time.monotonic() - t0


@pytest.mark.slow
def test_async_weights_synced_and_buffer_filled(async_run):
    summary, probe, run_dir, wall = async_run
    assert summary["buffer_len"] >= 256 and summary["updates"] > 0, summary
    assert summary["syncs"] >= 2 and summary["pushed_version"] > 0, summary
    assert len(probe.checked) >= 2, probe.checked
    for version, same, moved in probe.checked:
        assert same, "acting policy != last pushed weights"
        assert moved, "acting policy still has its initial weights"
    assert (run_dir / "train_metrics.csv").exists()
    # what the run wrote is on disk: a buffer opened on its directory finds every transition
    from collectors.buffer import make_replay_buffer, make_write_transforms, recover_buffer

    again = make_replay_buffer(20_000, run_dir / "buffer", make_write_transforms(), existsok=True)
    assert recover_buffer(again, run_dir / "buffer") == (summary["buffer_len"], 0)
    m = summary["metrics"]
    assert math.isfinite(m["loss_qvalue"]) and m["alpha"] > 0


@pytest.mark.slow
def test_killed_trainer_reported_and_acting_goes_on(async_run):
    summary, probe, run_dir, wall = async_run
    assert probe.killed_at is not None, "trainer was never killed (training did not start?)"
    assert summary["trainer_died"] and "signal 9" in summary["trainer_report"], summary
    assert summary["agent_enabled"] == 0
    assert summary["acting_error"] is None
    assert probe.steps_after_kill and all(a == 0 for _, _, a in probe.steps_after_kill)
    steps = [s for _, s, _ in probe.steps_after_kill]
    assert steps[-1] > probe.killed_at[1] + 20 and steps == sorted(steps), (probe.killed_at, steps[-5:])


@pytest.mark.slow
def test_trainer_exception_reported_with_traceback(tmp_path):
    """A trainer that raises: its traceback is reported, the acting side keeps stepping."""
    from pipeline.learner.orchestrator import run_async

    # sac.update is checked by SACUpdater, which the trainer process builds: it raises there
    cfg = _learner_cfg(["sac.buffer_size=5000", "sac.update=no-such-mode"], log_every_s=1e9,
                       )
    seen = {}

    def tick(st):
        if st.trainer_dead:
            seen.setdefault("at", (time.monotonic(), st.counters.env_steps))
            if time.monotonic() - seen["at"][0] > 1.5:
                st.counters.request_stop()

    summary = run_async(make_toy_env, tmp_path, cfg=cfg, max_wall_s=30.0, on_tick=tick)
    assert summary["trainer_died"] and summary["trainer_exitcode"] == 1
    assert "ValueError" in summary["trainer_report"] and "no-such-mode" in summary["trainer_report"]
    assert summary["agent_enabled"] == 0 and summary["env_steps"] > seen["at"][1]


def test_a_dead_acting_process_calls_the_death_handlers_before_the_error():
    """``check_collector`` calls every registered handler with the error's message, even when one of them
    fails, then raises; outside the ``with`` block the handler is not called again."""
    from types import SimpleNamespace

    from collectors.acting import ActingProcessDied, acting_death_handler, check_collector

    dead = SimpleNamespace(procs=[SimpleNamespace(pid=4242, exitcode=-9, is_alive=lambda: False)])
    calls: list[str] = []

    def failing(reason: str) -> None:
        raise OSError("the car's node is gone")

    with acting_death_handler(failing), acting_death_handler(calls.append):
        with pytest.raises(ActingProcessDied, match=r"pid 4242\) is dead, exit code -9 \(signal 9\)"):
            check_collector(dead)
    assert calls == ["acting process (collector worker 0, pid 4242) is dead, exit code -9 (signal 9)"]
    with pytest.raises(ActingProcessDied):
        check_collector(dead)
    assert len(calls) == 1
