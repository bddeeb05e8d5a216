"""The shared replay buffer: on-disk memmap storage, uniform sampling, write-side transforms.

    rb = make_replay_buffer(size, run_dir / "buffer", make_write_transforms(hdra))

* Storage: ``LazyMemmapStorage(size, scratch_dir=scratch_dir / "storage", shared_init=True)``.
  The first write (in the acting process: the collector writes straight into the buffer)
  creates the memmap files in the run directory; every other process maps the same files on
  its first read (``shared_init``), so no data is copied between processes and what was
  collected is on disk if any process dies. Length, cursor and write count are
  ``mp.Value``s shared by every copy of the buffer.
  Why ``shared_init``: a lazy storage that is not initialised cannot be sent to another
  process ("Cowardly refusing ..."), and without ``shared_init`` the collector initialises it
  in the main process by pushing a fake frame through ``extend`` -- i.e. through the
  (stateful) write transforms, which would keep that fake frame in their hold-back state.
* Sampling: ``RandomSampler`` (uniform, with replacement).
* Write transforms run on ``extend`` (TorchRL: ``_inv_call``), in the *given list order*.
  TorchRL's ``Compose`` runs inverse steps in reverse list order and passes ``None`` on to the
  next step; :class:`WriteChain` runs them in list order and stops at the first step that
  returns ``None`` or an empty batch (a hold-back transform that released nothing), which
  ``ReplayBuffer.extend`` accepts (writes nothing). A :class:`DropKeys` step runs first
  (``loc``/``scale``/``action_log_prob``: policy outputs that random warm-up frames lack, and
  ``MultiStepTransform``'s ``torch.cat`` fails on mismatched keys).
  A :class:`StoredAction` step follows: the action a safety filter executed replaces the policy's.
  The transforms keep their state in the one process that writes (the acting worker).
* Resume, after a clean stop or a kill: :func:`recover_buffer` maps the storage files in place and
  counts the rows written (TorchRL's ``dumps``/``loads`` metadata would be stale after a kill).
"""
from __future__ import annotations

import pickle
from pathlib import Path
from typing import Callable

import torch
from tensordict import LazyStackedTensorDict, TensorDict, TensorDictBase
from torchrl.data import LazyMemmapStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import RandomSampler
from torchrl.envs import Compose, MultiStepTransform, Transform

POLICY_OUTPUT_KEYS = ("loc", "scale", "action_log_prob")


class DropKeys(Transform):
    """Write-side: drop keys (policy outputs) so every written frame has the same keys."""

    def __init__(self, keys=POLICY_OUTPUT_KEYS):
        super().__init__()
        self.drop = tuple(keys)

    def _inv_call(self, td: TensorDictBase) -> TensorDictBase:
        return td.exclude(*self.drop)

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        return td

    forward = _call


STORED_ACTION = "stored_action"  # the env's info: the action a transition stores (rl_env.env.RacingEnv.step)
STREAM = "stream"  # the env's info in pretraining: which worker's env a transition is from (rl_env.domains)


class StoredAction(Transform):
    """Write-side: the transition's action becomes ``("next", "stored_action")`` where the env reports one
    (a safety filter that changed the command: what the car executed), and the key is dropped.

    TorchRL writes the policy's output as the action; a filter between policy and car is outside its
    collector, so the env passes what was executed through its info dict (``GymWrapper``'s info reader)."""

    def _inv_call(self, td: TensorDictBase) -> TensorDictBase:
        key = ("next", STORED_ACTION)
        if key in td.keys(True):
            td = td.clone(False)
            td.set("action", td.get(key).to(td.get("action").dtype))
        return td.exclude(key, STORED_ACTION)

    def _call(self, td: TensorDictBase) -> TensorDictBase:
        return td

    forward = _call


class HoldBackPassThrough(Transform):
    """Placeholder for HDRA with its write-side behaviour: holds the last ``hold`` frames back.

    Each write releases everything but the newest ``hold`` frames (in order) and returns
    ``None`` when nothing can be released, like a transform that needs look-ahead. Values are
    passed through unchanged. Data must be time-ordered along the last batch dim.
    """

    def __init__(self, hold: int = 2):
        super().__init__()
        self.hold = int(hold)
        self._held = None

    def _inv_call(self, td: TensorDictBase) -> TensorDictBase | None:
        if td is None:
            return None
        cat = td if self._held is None else torch.cat([self._held, td], -1)
        if cat.shape[-1] <= self.hold:
            self._held = cat
            return None
        self._held = cat[..., cat.shape[-1] - self.hold:].clone() if self.hold else None
        return cat[..., : cat.shape[-1] - self.hold]

    def _call(self, td):
        return td

    forward = _call


class WriteChain(Compose):
    """Compose whose write (inverse) steps run in list order and stop on None/empty output."""

    def _inv_call(self, td):
        for t in self.transforms:
            td = t._inv_call(td)
            if td is None or td.numel() == 0:
                return None
        return td

    def inv(self, td):
        if isinstance(td, LazyStackedTensorDict):
            # an in-process Collector can hand over a lazy stack (e.g. envs with non-tensor
            # entries); slicing an empty range of one fails in tensordict 0.14: densify first
            return self._inv_call(td.contiguous())
        return self._inv_call(td.clone(False))


def make_write_transforms(hdra: Transform | None = None, *, n_steps: int = 3,
                          gamma: float = 0.96) -> list[Transform]:
    """The default write chain: HDRA (or the hold-back placeholder) then n-step.

    ``MultiStepTransform(done_keys=["done"])``: the n-step window is cut at ``("next","done")``
    (never crosses an episode boundary) and ``("next","terminated"/"truncated")`` are taken
    from the last step of the window, so the TD target does not bootstrap past a terminal
    state. ``steps_to_next_obs`` = actual k <= n and ``gamma`` = gamma**k are written.
    """
    if hdra is None:
        hdra = HoldBackPassThrough(hold=2)
    return [hdra, MultiStepTransform(n_steps=n_steps, gamma=gamma, done_keys=["done"])]


def make_replay_buffer(size: int, scratch_dir: Path | str, write_transforms: list[Transform] | None,
                       *, batch_size: int = 256, drop_keys=POLICY_OUTPUT_KEYS,
                       existsok: bool = False) -> ReplayBuffer:
    """Uniform replay buffer over a shared on-disk memmap storage (see module doc).

    ``scratch_dir``: e.g. ``run_dir / "buffer"``; the memmap files go to ``scratch_dir/storage``.
    ``existsok=True`` to reuse files already there (see :func:`recover_buffer` for resuming).
    ``write_transforms=None``: no write steps at all (the writer applies them: :class:`StreamWriter`).
    """
    scratch_dir = Path(scratch_dir).absolute()
    scratch_dir.mkdir(parents=True, exist_ok=True)
    storage = LazyMemmapStorage(int(size), scratch_dir=scratch_dir / "storage", shared_init=True,
                                existsok=existsok, auto_cleanup=False)
    rb = ReplayBuffer(storage=storage, sampler=RandomSampler(),
                      transform=None if write_transforms is None else make_write_chain(write_transforms, drop_keys),
                      batch_size=batch_size, shared=True)
    return rb


def make_write_chain(write_transforms: list[Transform], drop_keys=POLICY_OUTPUT_KEYS) -> WriteChain:
    """The buffer's write steps: drop the policy outputs, store the executed action, then ``write_transforms``."""
    return WriteChain(*([DropKeys(drop_keys)] if drop_keys else []), StoredAction(), *write_transforms)


class StreamWriter:
    """Writes batches from several envs into one buffer (made with ``write_transforms=None``), each env's
    through its own write chain: the chain's hold-back steps (HDRA, n-step) keep state per trajectory
    stream, so transitions of two envs never meet in one n-step window. The stream is each batch's
    ``("next", "stream")`` (``collectors.env_factory.make_domain_env``); a batch is one env's frames in order.
    Written by hand: TorchRL's buffer transforms hold one state, for a single writer."""

    def __init__(self, rb: ReplayBuffer, make_transforms: Callable[[], list[Transform]]):
        self.rb, self.make_transforms = rb, make_transforms
        self.chains: dict[int, WriteChain] = {}

    def extend(self, batch: TensorDictBase) -> int:
        """Write one env's batch; returns the number of transitions that reached the buffer."""
        batch = batch.reshape(-1)
        streams = batch.get(("next", STREAM)).unique()
        if len(streams) != 1:
            raise ValueError(f"a batch of {len(streams)} streams: StreamWriter takes one env's frames at a time")
        stream = int(streams[0])
        chain = self.chains.setdefault(stream, make_write_chain(self.make_transforms()))
        out = chain.inv(batch.exclude(("next", STREAM), STREAM))
        if out is None:
            return 0
        self.rb.extend(out)
        return out.numel()


def _ensure_attached(rb: ReplayBuffer) -> bool:
    """Map the shared storage in this process if another process initialised it."""
    st = rb.storage
    if st.initialized:
        return True
    ev = getattr(st, "_init_event", None)
    if ev is not None and ev.is_set():
        st._wait_for_init()
        return True
    return False


def buffer_ready(rb: ReplayBuffer, min_frames: int) -> bool:
    return len(rb) >= min_frames and _ensure_attached(rb)


TRAIN_KEYS = ("observation", "action", ("next", "reward"), ("next", "observation"),
              ("next", "terminated"), "steps_to_next_obs")


class UniformBatchSampler:
    """Uniform batches straight from the shared storage's tensors, for the training hot loop.

    Same distribution as ``ReplayBuffer.sample`` with its ``RandomSampler`` (uniform with
    replacement over ``len(rb)``), but it indexes the memmap leaves it needs directly and
    skips the buffer's locks, collate and *read-side* transforms (all identity in the default
    chain; use ``rb.sample()`` if a transform acts on sampling): ~0.1 ms instead of ~0.6 ms
    for 256 transitions here. Returns the tensors of ``keys`` in order (default: the tuple
    ``losses.nstep_sac.SACUpdater`` takes).
    """

    def __init__(self, rb: ReplayBuffer, batch_size: int = 256, keys=TRAIN_KEYS,
                 generator: torch.Generator | None = None):
        self.rb, self.batch_size, self.keys = rb, int(batch_size), tuple(keys)
        self.generator = generator
        self._leaves = None

    def __call__(self) -> list[torch.Tensor]:
        if self._leaves is None:
            if not _ensure_attached(self.rb):
                raise RuntimeError("UniformBatchSampler: the buffer holds no data yet")
            st = self.rb.storage._storage
            # 1-step data (no MultiStepTransform): steps_to_next_obs = 1
            self._leaves = [st.get(k, None) for k in self.keys]
            if any(t is None and k != "steps_to_next_obs" for t, k in zip(self._leaves, self.keys)):
                raise KeyError(f"buffer lacks one of {self.keys}")
            self._ones = torch.ones(self.batch_size, dtype=torch.int64)
        n = len(self.rb.storage)
        idx = torch.randint(n, (self.batch_size,), generator=self.generator)
        return [self._ones if t is None else t[idx] for t in self._leaves]


_TORN_ROWS = 8  # rows at the end of the written part that a kill can leave half written


def recover_buffer(rb: ReplayBuffer, scratch_dir: Path | str) -> tuple[int, int]:
    """Map the storage of a buffer whose writer may have died (a kill, a power cut) and count what
    it holds: every row the acting process finished writing, whether or not the length was saved
    since. Returns (rows kept, rows dropped).

    TorchRL saves the length and the cursor only on ``dumps``, which a killed process never reaches,
    while the memmap files hold every transition written; so a resume, after a kill or a clean stop
    alike, counts the rows in the files. Rows are written in order from row 0; a written row has
    ``steps_to_next_obs >= 1`` (MultiStepTransform writes 1..n) and non-zero observations (a racing
    observation is never all zeros: the look-ahead points lie ahead of the car), an unwritten one is
    all zeros. A torn last write (some keys written, others not) is dropped and counted.
    Written by hand: TorchRL has no recovery of a storage from its files alone.
    """
    storage_dir = Path(scratch_dir).absolute() / "storage"
    if not (storage_dir / "meta.json").is_file():
        return 0, 0  # nothing was ever written
    data = TensorDict.load_memmap(storage_dir)
    size = len(data)
    steps = data.get("steps_to_next_obs").reshape(size, -1)[:, 0] > 0
    invalid = torch.nonzero(~steps)
    n = int(invalid[0]) if len(invalid) else size  # rows 0..n-1 have their n-step fields
    # a torn write only touches the last rows: check every key there (not all 1M rows: 0.5 GB each)
    lo, hi = max(n - _TORN_ROWS, 0), min(n + _TORN_ROWS, size)
    rows = data[lo:hi]
    obs = rows.get("observation").reshape(hi - lo, -1).abs().sum(-1) > 0
    nxt = rows.get(("next", "observation")).reshape(hi - lo, -1).abs().sum(-1) > 0
    window_steps = steps[lo:hi]
    valid, written = window_steps & obs & nxt, window_steps | obs | nxt
    bad = torch.nonzero(~valid[: n - lo])
    kept = lo + int(bad[0]) if len(bad) else n
    dropped = int(written[kept - lo:].sum())
    storage = rb.storage
    storage._storage = data
    storage.initialized = True
    ev = getattr(storage, "_init_event", None)
    if ev is not None:
        ev.set()  # the storage exists now: other processes attach instead of initialising
    storage._len = kept
    rb._writer._cursor = kept % storage.max_size  # a wrapped buffer (full) goes on from row 0
    rb._writer._write_count = kept
    return kept, dropped


# Prior data: transitions of a pretraining mixed into the first on-board batches (RLPD's symmetric sampling,
# Ball et al. 2023, with a share that falls to zero). By hand: TorchRL's replay buffers sample one storage at a time.
PRIOR_HALF = ("observation", ("next", "observation"))  # stored in float16: half the file, 3 digits of metres and m/s


def _prior_name(key: str | tuple[str, ...]) -> str:
    """A :data:`TRAIN_KEYS` key as the file's flat name (``next/reward``)."""
    return key if isinstance(key, str) else "/".join(key)


def save_prior(rb: ReplayBuffer, path: Path | str, rows: int, provenance: dict, seed: int = 0) -> int:
    """Write a uniform sample of ``rows`` of the buffer's transitions (all if it holds fewer) as ``path``: the
    tensors :class:`PriorMixSampler` draws (:data:`TRAIN_KEYS`) and the ``provenance`` of the run they are from."""
    if not _ensure_attached(rb):
        raise RuntimeError("save_prior: the buffer holds no data")
    st, n = rb.storage._storage, len(rb.storage)
    idx = torch.randperm(n, generator=torch.Generator().manual_seed(seed))[:rows].sort().values
    data = {}
    for key in TRAIN_KEYS:
        t = st.get(key, None)
        t = torch.ones(len(idx), dtype=torch.int64) if t is None else t[idx].clone()  # 1-step data: k = 1
        data[_prior_name(key)] = t.half() if key in PRIOR_HALF else t
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    torch.save({"transitions": data, "provenance": provenance}, path)
    return len(idx)


class PriorError(ValueError):
    """A prior-data file that cannot be used by this run (one line)."""


def load_prior(path: Path | str, obs_dim: int) -> list[torch.Tensor]:
    """The tensors of :data:`TRAIN_KEYS` of a :func:`save_prior` file, in float32 where the buffer has it."""
    try:
        data = torch.load(path, weights_only=True)["transitions"]
        tensors = [data[_prior_name(k)] for k in TRAIN_KEYS]
    except (OSError, RuntimeError, KeyError, TypeError, EOFError, pickle.UnpicklingError) as e:
        first = (str(e).splitlines() or [""])[0][:120]
        raise PriorError(f"{path}: not a prior-data file of pipeline.pretrain ({type(e).__name__}: {first})") from None
    if tensors[0].shape[-1] != obs_dim:
        raise PriorError(f"{path}: observations of {tensors[0].shape[-1]} values, this run's have {obs_dim}")
    return [t.float() if k in PRIOR_HALF else t for t, k in zip(tensors, TRAIN_KEYS)]


class PriorMixSampler:
    """Batches of which a share comes from prior data, the rest from the buffer (``online``, a
    :class:`UniformBatchSampler`): ``fraction`` of the batch at update 0, falling linearly to none at update
    ``updates``; ``done``: the updates the run has made already (a resumed run goes on with the schedule)."""

    def __init__(self, online: UniformBatchSampler, prior: list[torch.Tensor], fraction: float, updates: int,
                 done: int = 0):
        self.online, self.prior, self.fraction, self.updates = online, prior, float(fraction), int(updates)
        self.done = int(done)

    def prior_rows(self) -> int:
        """Rows of the next batch drawn from the prior data."""
        left = max(1.0 - self.done / self.updates, 0.0) if self.updates > 0 else 0.0
        return round(self.online.batch_size * self.fraction * left)

    def __call__(self) -> list[torch.Tensor]:
        k = self.prior_rows()
        self.done += 1
        batch = self.online()
        if k == 0:
            return batch
        idx = torch.randint(len(self.prior[0]), (k,))
        return [torch.cat([p[idx], b[k:]]) for p, b in zip(self.prior, batch)]
