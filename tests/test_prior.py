"""Prior data (``prior.data``): a sample of a pretraining's buffer written beside its checkpoint, mixed into the
first on-board batches with a share that falls to none, where a resumed run goes on with the schedule."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from collectors.buffer import TRAIN_KEYS, PriorError, PriorMixSampler, UniformBatchSampler, load_prior, make_replay_buffer, save_prior
from pipeline.learner.config import PriorConfig
from pipeline.learner.trainer import make_sampler
from pipeline.runs.runner import learner_config
from pipeline.runs.validate import check_prior, validate_train_config
from rl_env.factory import default_config, rl_config


def transitions(n: int, value: float, dim: int = 4) -> TensorDict:
    """``n`` written transitions whose observations all hold ``value`` (prior and on-board rows told apart)."""
    obs = torch.full((n, dim), value)
    return TensorDict({"observation": obs, "action": torch.zeros(n, 2), "steps_to_next_obs": torch.full((n,), 3),
                       "next": {"observation": obs + 1, "reward": torch.ones(n, 1),
                                "terminated": torch.zeros(n, 1, dtype=torch.bool)}}, batch_size=[n])


def buffer_of(path: Path, n: int, value: float, dim: int = 4):
    rb = make_replay_buffer(1000, path, None, batch_size=16)
    rb.extend(transitions(n, value, dim))
    return rb


def test_a_pretraining_buffers_sample_round_trips_through_its_file(tmp_path):
    """``save_prior``: distinct rows of the buffer (no more than it holds), every key the update takes, the run's
    provenance beside them; ``load_prior`` gives them back in the update's dtypes."""
    rb = buffer_of(tmp_path / "pre", 50, 0.0)
    rb.storage._storage["observation"][:50] = torch.arange(50.0)[:, None]  # row i: observation i
    path = tmp_path / "tiny.prior.pt"
    assert save_prior(rb, path, 20, {"command": "python -m pipeline.pretrain"}) == 20
    prior = load_prior(path, obs_dim=4)
    assert [t.shape[0] for t in prior] == [20] * len(TRAIN_KEYS)
    assert len(set(prior[0][:, 0].tolist())) == 20 and prior[0].dtype == torch.float32  # stored in half, read in full
    assert torch.equal(prior[-1], torch.full((20,), 3))  # steps_to_next_obs: the n-step windows' k
    assert torch.load(path, weights_only=True)["provenance"]["command"] == "python -m pipeline.pretrain"
    assert save_prior(rb, tmp_path / "all.prior.pt", 500, {}) == 50  # the buffer holds fewer: all of it
    with pytest.raises(PriorError, match="observations of 4 values, this run's have 9"):
        load_prior(path, obs_dim=9)


def test_the_prior_share_of_a_batch_falls_linearly_to_none_and_a_resumed_run_goes_on_with_it(tmp_path):
    """Half the batch from the prior data at the first update, a quarter halfway, none from ``updates`` on; a run
    that resumes after 75 updates of 100 starts at an eighth."""
    online = UniformBatchSampler(buffer_of(tmp_path / "board", 40, 1.0), batch_size=16)
    prior = load_prior_of(tmp_path, value=-5.0)

    def prior_rows(sampler) -> int:
        return int((sampler()[0][:, 0] == -5.0).sum())  # rows from the prior data in the next batch

    sampler = PriorMixSampler(online, prior, fraction=0.5, updates=100)
    seen = [prior_rows(sampler) for _ in range(120)]
    assert seen[0] == 8 and seen[50] == 4 and seen[99] == 0 and seen[100:] == [0] * 20
    assert all(a >= b for a, b in zip(seen, seen[1:]))
    assert prior_rows(PriorMixSampler(online, prior, 0.5, 100, done=75)) == 2
    assert all(len(t) == 16 for t in sampler())  # the batch size the compiled update was built for


def load_prior_of(tmp_path: Path, value: float) -> list[torch.Tensor]:
    save_prior(buffer_of(tmp_path / "pre", 30, value), tmp_path / "p.prior.pt", 30, {})
    return load_prior(tmp_path / "p.prior.pt", obs_dim=4)


@pytest.fixture
def board_prior(tmp_path) -> Path:
    """A prior-data file whose observations fit the default run (its rows: observations of -5)."""
    path = tmp_path / "board.prior.pt"
    save_prior(buffer_of(tmp_path / "pre", 300, -5.0, dim=rl_config(default_config()).obs_size), path, 300, {})
    return path


def test_an_on_board_run_mixes_prior_data_into_its_batches_from_its_own_update_count(tmp_path, board_prior):
    """``prior.data=<file>``: it fits the default run (what pipeline.train checks), the trainer's sampler draws from
    it at the share of the run's update count, and without it the batches are the buffer's."""
    cfg = default_config([f"prior.data={board_prior}"])
    check_prior(cfg)
    lcfg = learner_config(cfg)
    assert lcfg.prior == PriorConfig(data=str(board_prior), fraction=0.5, updates=9600)  # conf/train.yaml's
    rb = buffer_of(tmp_path / "board", 300, 1e3, dim=rl_config(cfg).obs_size)  # on-board rows: observations of 1000
    fresh, resumed = make_sampler(rb, lcfg), make_sampler(rb, lcfg, updates_done=4800)
    assert (fresh()[0] == -5.0).all(-1).sum() == 128 and (resumed()[0] == -5.0).all(-1).sum() == 64  # of 256
    assert isinstance(make_sampler(rb, learner_config(default_config())), UniformBatchSampler)


@pytest.mark.parametrize("overrides, message", [
    (["rl.n_points=5"], "observations of 129 values, this run's have"),
    (["sac.update=torchrl"], "works with sac.update=fast_bf16"),
])
def test_prior_data_that_does_not_fit_the_run_is_one_line(board_prior, overrides, message):
    with pytest.raises(ValueError) as e:
        validate_train_config(default_config([f"prior.data={board_prior}", *overrides]))
    assert message in str(e.value) and "\n" not in str(e.value) and f"prior.data={board_prior}" in str(e.value)
