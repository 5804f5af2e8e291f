"""Mixed training batches: RGB-D instances and canonical 3D shapes in every batch.

The CASS paper trains its first stage with a "mixed batch of size 8 which randomly mixes
the training data of RGBD encoding and 3D encoding": the VAE's two encoders see both
modalities in each step, which matches their feature distributions. With ``mixing="fixed"``
(the default) every batch holds ``rgbd_per_batch`` instances and ``batch_size -
rgbd_per_batch`` shapes (a fixed split, so both halves always batch; which instances and
which shapes is random). With ``mixing="random"`` (the paper's) each of the ``batch_size``
places is an instance with probability ``rgbd_per_batch / batch_size`` and a shape
otherwise, so a batch may hold one half only; the counts are a seeded function of the
iteration (:meth:`MixedBatchSampler.rgbd_count`).

Each half is drawn from its own endless stream: epoch ``e`` of a stream is a permutation of
its dataset seeded by ``(seed, stream, e)``, sharded like ``DistributedSampler`` (padded to a
multiple of ``world_size`` by repeating its start; rank ``r`` takes every ``world_size``-th
element from ``r``), so ranks see disjoint parts that together cover the dataset. Batch
``i`` takes positions ``[i * b, (i + 1) * b)`` of the rank's stream, and every item is a pure
function of its key ``(index, epoch_seed)``: batch ``i`` is a pure function of
``(seed, rank, world_size, i)``, whatever the number of DataLoader workers, and a resumed
run (:meth:`MixedBatchLoader.load_state_dict`) continues with exactly the batches an
uninterrupted one would have seen. Training is counted in iterations: the loader never
ends unless given ``iterations``.
"""

from __future__ import annotations

import itertools
import warnings
from collections import OrderedDict

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from cass.errors import InputError

__all__ = [
    "MixedBatchLoader",
    "MixedBatchSampler",
    "MixedItems",
    "collate_mixed",
    "epoch_seed",
    "RGBD",
    "SHAPE",
]

RGBD, SHAPE = "rgbd", "shape"
_STREAM_ID = {RGBD: 0, SHAPE: 1}
MIXINGS = ("fixed", "random")
# random mixing draws the batches' instance counts in seeded chunks of this many iterations
_COUNT_CHUNK = 4096


def epoch_seed(seed: int, stream: str, epoch: int) -> int:
    """The epoch seed handed to a stream's items in epoch ``epoch`` (a uint32)."""
    return int(np.random.SeedSequence([seed, _STREAM_ID[stream], epoch]).generate_state(1)[0])


def _check_int(name: str, v, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
        raise InputError(f"{name}={v!r}: expected an integer >= {low}")
    return int(v)


class _Stream:
    """One rank's endless sequence of dataset indices (epochs of seeded permutations)."""

    def __init__(self, name: str, n: int, seed: int, rank: int, world_size: int):
        self.name, self.n, self.seed, self.rank, self.world = name, n, seed, rank, world_size
        self.per_rank = -(-n // world_size) if n else 0
        self._perms: OrderedDict[int, np.ndarray] = OrderedDict()

    def _perm(self, epoch: int) -> np.ndarray:
        if epoch not in self._perms:
            rng = np.random.default_rng([self.seed, _STREAM_ID[self.name], epoch, 7])
            perm = rng.permutation(self.n)
            pad = self.per_rank * self.world - self.n
            perm = np.concatenate([perm, perm[:pad]]) if pad else perm
            self._perms[epoch] = perm[self.rank :: self.world]
            if len(self._perms) > 4:
                self._perms.popitem(last=False)
        return self._perms[epoch]

    def position(self, g: int) -> tuple[int, int]:
        """``(epoch, offset)`` of stream position ``g``."""
        return divmod(g, self.per_rank)

    def keys(self, start: int, count: int) -> list[tuple[str, int, int]]:
        """Keys ``(stream, index, epoch_seed)`` of positions ``[start, start + count)``."""
        out = []
        for g in range(start, start + count):
            epoch, offset = self.position(g)
            out.append(
                (self.name, int(self._perm(epoch)[offset]), epoch_seed(self.seed, self.name, epoch))
            )
        return out


class MixedBatchSampler:
    """Batch sampler: for each iteration, the keys of its instances then of its shapes.

    Args:
        n_instances: size of the instance dataset.
        n_shapes: size of the shape dataset (may be 0 when ``rgbd_per_batch == batch_size``).
        batch_size: items per batch (instances + shapes).
        rgbd_per_batch: instances per batch (default: half the batch, rounded down).
        seed: seed of the permutations and of the items' epoch seeds.
        rank: this process's rank.
        world_size: number of ranks.
        start: first iteration to yield.
        iterations: stop before this iteration (``None``: never stop).
        mixing: ``"fixed"`` (``rgbd_per_batch`` instances in every batch) or ``"random"``
            (each place an instance with probability ``rgbd_per_batch / batch_size``).

    Yields:
        lists of keys ``(stream, index, epoch_seed)`` with ``stream`` :data:`RGBD` or
        :data:`SHAPE`, for :class:`MixedItems`.
    """

    def __init__(
        self,
        n_instances: int,
        n_shapes: int,
        batch_size: int = 8,
        rgbd_per_batch: int | None = None,
        *,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        start: int = 0,
        iterations: int | None = None,
        mixing: str = "fixed",
    ):
        if mixing not in MIXINGS:
            raise InputError(f"mixing={mixing!r}: expected one of {list(MIXINGS)}")
        self.mixing = mixing
        self._chunk_counts: dict[int, np.ndarray] = {}
        self._chunk_starts: list[int] = [0]  # instances before each chunk
        self.batch_size = _check_int("batch_size", batch_size, 1)
        b = self.batch_size // 2 if rgbd_per_batch is None else rgbd_per_batch
        self.rgbd_per_batch = _check_int("rgbd_per_batch", b, 0)
        if self.rgbd_per_batch > self.batch_size:
            raise InputError(
                f"rgbd_per_batch={self.rgbd_per_batch}: more than batch_size={self.batch_size}"
            )
        self.shapes_per_batch = self.batch_size - self.rgbd_per_batch
        self.seed = _check_int("seed", seed, 0)
        self.world_size = _check_int("world_size", world_size, 1)
        self.rank = _check_int("rank", rank, 0)
        if self.rank >= self.world_size:
            raise InputError(f"rank={rank}: expected 0 <= rank < world_size={world_size}")
        self.n_instances = _check_int("n_instances", n_instances, 0)
        self.n_shapes = _check_int("n_shapes", n_shapes, 0)
        if self.rgbd_per_batch and not self.n_instances:
            raise InputError("the instance dataset is empty but rgbd_per_batch > 0")
        if mixing == "random" and not (self.n_instances and self.n_shapes):
            raise InputError(
                "mixing='random' draws instances and shapes: both datasets must be non-empty"
            )
        if self.shapes_per_batch and not self.n_shapes:
            raise InputError(
                f"no shapes to fill {self.shapes_per_batch} places per batch: give a shape "
                "dataset or set rgbd_per_batch = batch_size"
            )
        self.start = _check_int("start", start, 0)
        self.iterations = None if iterations is None else _check_int("iterations", iterations, 0)
        args = (self.seed, self.rank, self.world_size)
        self.rgbd = _Stream(RGBD, self.n_instances, *args)
        self.shape = _Stream(SHAPE, self.n_shapes, *args)

    def _counts(self, chunk: int) -> np.ndarray:
        """The instance counts of the batches of one chunk of iterations (random mixing)."""
        if chunk not in self._chunk_counts:
            rng = np.random.default_rng([self.seed, 11, chunk])
            p = self.rgbd_per_batch / self.batch_size
            self._chunk_counts[chunk] = rng.binomial(self.batch_size, p, _COUNT_CHUNK)
            if len(self._chunk_counts) > 4:
                self._chunk_counts.pop(next(iter(self._chunk_counts)))
        return self._chunk_counts[chunk]

    def rgbd_count(self, iteration: int) -> int:
        """Instances in batch ``iteration`` (the rest of its ``batch_size`` are shapes)."""
        if self.mixing == "fixed":
            return self.rgbd_per_batch
        chunk, k = divmod(iteration, _COUNT_CHUNK)
        return int(self._counts(chunk)[k])

    def rgbd_start(self, iteration: int) -> int:
        """Instances drawn before batch ``iteration`` (its position in the instance stream)."""
        if self.mixing == "fixed":
            return iteration * self.rgbd_per_batch
        chunk, k = divmod(iteration, _COUNT_CHUNK)
        while len(self._chunk_starts) <= chunk:  # totals of the chunks before, once each
            c = len(self._chunk_starts) - 1
            self._chunk_starts.append(self._chunk_starts[-1] + int(self._counts(c).sum()))
        return self._chunk_starts[chunk] + int(self._counts(chunk)[:k].sum())

    def batch(self, iteration: int) -> list[tuple[str, int, int]]:
        """The keys of batch ``iteration`` (instances first)."""
        i0, bi = self.rgbd_start(iteration), self.rgbd_count(iteration)
        s0 = iteration * self.batch_size - i0  # every place not an instance is a shape
        return self.rgbd.keys(i0, bi) + self.shape.keys(s0, self.batch_size - bi)

    def positions(self, iteration: int) -> dict[str, int]:
        """Epoch and offset of each stream at the start of batch ``iteration``."""
        i0 = self.rgbd_start(iteration)
        s0 = iteration * self.batch_size - i0
        out = {}
        for name, stream, g in (("instance", self.rgbd, i0), ("shape", self.shape, s0)):
            e, p = stream.position(g) if stream.per_rank else (0, 0)
            out[f"{name}_epoch"], out[f"{name}_position"] = e, p
        return out

    def __iter__(self):
        stop = self.iterations
        for i in itertools.count(self.start) if stop is None else range(self.start, stop):
            yield self.batch(i)


class MixedItems(Dataset):
    """Map-style dataset over both halves: key ``(stream, index, epoch_seed)`` -> item.

    Args:
        instances: the RGB-D instance dataset (keys ``(index, epoch_seed)``).
        shapes: the shape dataset, or ``None``.
    """

    def __init__(self, instances: Dataset, shapes: Dataset | None):
        self.instances, self.shapes = instances, shapes

    def __len__(self) -> int:
        return len(self.instances) + (len(self.shapes) if self.shapes is not None else 0)

    def __getitem__(self, key) -> dict:
        stream, index, seed = key
        if stream == RGBD:
            return self.instances[(index, seed)]
        if stream == SHAPE and self.shapes is not None:
            return self.shapes[(index, seed)]
        raise KeyError(f"mixed-batch key {key!r}: unknown stream or no shape dataset")


def collate_mixed(items: list[dict]) -> dict:
    """Stack a mixed batch.

    Returns:
        The instance keys stacked over the ``B_rgbd`` instances (``frame`` as a list of
        str) and ``shapes (B3, M, 3)``, ``shape_class_id (B3,)`` over the shapes; the keys
        of a half with no items in the batch are absent.
    """
    rgbd = [it for it in items if "shapes" not in it]
    shapes = [it for it in items if "shapes" in it]
    out: dict = {}
    if rgbd:
        for k in rgbd[0]:
            vals = [it[k] for it in rgbd]
            out[k] = torch.stack(vals) if torch.is_tensor(vals[0]) else list(vals)
    if shapes:
        for k in ("shapes", "shape_class_id"):
            out[k] = torch.stack([it[k] for it in shapes])
    return out


def _worker_init_fresh(_worker_id: int) -> None:
    """One OpenCV thread per worker (torch already runs one). Only for spawned or
    forkserver workers: in a forked child ``cv2.setNumThreads`` waits forever on the
    parent's thread pool (seen with OpenCV 4 after the parent used cv2 in parallel)."""
    import cv2

    cv2.setNumThreads(1)


class MixedBatchLoader:
    """Endless, seeded, resumable iterator of mixed batches (optionally multi-process).

    Args:
        instances: :class:`~cass.datasets.instances.InstanceDataset` (or any dataset taking
            ``(index, epoch_seed)`` keys).
        shapes: :class:`~cass.datasets.shape_set.ShapeCloudDataset`, or ``None`` when
            ``rgbd_per_batch == batch_size``.
        batch_size: items per batch ``B`` (the paper: 8).
        rgbd_per_batch: instances per batch ``B_rgbd`` (default ``B // 2``); the other
            ``B3 = B - B_rgbd`` are shapes.
        seed: seed of the sequence (permutations and item draws).
        rank: this process's rank; ``world_size``: number of ranks. Ranks see disjoint
            parts of each dataset (see the module doc).
        num_workers: DataLoader worker processes (0: load in this process).
        mp_context: the workers' start method. The default ``"spawn"`` starts clean
            processes (scripts need the usual ``if __name__ == "__main__"`` guard): forked
            workers can hang forever in OpenCV once the parent has used its thread pool.
            ``"forkserver"``, ``"fork"`` or ``None`` (torch's default) are accepted.
        pin_memory: pin batches (for CUDA).
        prefetch_factor: batches prefetched per worker.
        iterations: stop after this many batches in all (``None``: endless).
        start_iteration: the first batch (prefer :meth:`load_state_dict` to resume).
        mixing: ``"fixed"`` or ``"random"`` (see the module doc).

    ``next(loader)`` gives a dict (``S`` crop, ``P`` points, ``M`` model points)::

        rgb (B_rgbd, 3, S, S) float32     choose (B_rgbd, P) int64
        points (B_rgbd, P, 3) float32     class_id (B_rgbd,) int64
        model_points (B_rgbd, M, 3)       R (B_rgbd, 3, 3), t (B_rgbd, 3), size (B_rgbd, 3)
        symmetric (B_rgbd,) bool          instance_id (B_rgbd,) int64, bbox (B_rgbd, 4) int64
        frame: list of B_rgbd str
        shapes (B3, M, 3) float32         shape_class_id (B3,) int64

    (the keys of a half with 0 items per batch are absent).
    """

    def __init__(
        self,
        instances: Dataset,
        shapes: Dataset | None = None,
        batch_size: int = 8,
        rgbd_per_batch: int | None = None,
        *,
        seed: int = 0,
        rank: int = 0,
        world_size: int = 1,
        num_workers: int = 0,
        mp_context: str | None = "spawn",
        pin_memory: bool = False,
        prefetch_factor: int = 2,
        iterations: int | None = None,
        start_iteration: int = 0,
        mixing: str = "fixed",
    ):
        self.items = MixedItems(instances, shapes)
        self.num_workers = _check_int("num_workers", num_workers, 0)
        if mp_context not in (None, "fork", "spawn", "forkserver"):
            raise InputError(
                f"mp_context={mp_context!r}: expected None, 'fork', 'spawn' or 'forkserver'"
            )
        self.mp_context = mp_context
        self.pin_memory = bool(pin_memory)
        self.prefetch_factor = _check_int("prefetch_factor", prefetch_factor, 1)
        self.sampler = MixedBatchSampler(
            len(instances),
            len(shapes) if shapes is not None else 0,
            batch_size,
            rgbd_per_batch,
            seed=seed,
            rank=rank,
            world_size=world_size,
            start=start_iteration,
            iterations=iterations,
            mixing=mixing,
        )
        self._iteration = self.sampler.start
        self._it = None

    @property
    def iteration(self) -> int:
        """Index of the next batch :meth:`__next__` returns."""
        return self._iteration

    def __iter__(self) -> MixedBatchLoader:
        return self

    def _start(self) -> None:
        s = self.sampler
        sampler = MixedBatchSampler(
            s.n_instances,
            s.n_shapes,
            s.batch_size,
            s.rgbd_per_batch,
            seed=s.seed,
            rank=s.rank,
            world_size=s.world_size,
            start=self._iteration,
            iterations=s.iterations,
            mixing=s.mixing,
        )
        kwargs = {}
        if self.num_workers:
            kwargs = {"prefetch_factor": self.prefetch_factor}
            if self.mp_context is not None:
                kwargs["multiprocessing_context"] = self.mp_context
            if self.mp_context in ("spawn", "forkserver"):
                kwargs["worker_init_fn"] = _worker_init_fresh
        loader = DataLoader(
            self.items,
            batch_sampler=sampler,
            collate_fn=collate_mixed,
            num_workers=self.num_workers,
            pin_memory=self.pin_memory,
            # its own generator: starting the iterator must not draw from torch's global
            # RNG, or a resumed run's model sampling would diverge from an uninterrupted one
            generator=torch.Generator().manual_seed(s.seed),
            **kwargs,
        )
        self._it = iter(loader)

    def __next__(self) -> dict:
        stop = self.sampler.iterations
        if stop is not None and self._iteration >= stop:
            raise StopIteration
        if self._it is None:
            self._start()
        batch = next(self._it)
        self._iteration += 1
        return batch

    def batch_keys(self, iteration: int) -> list[tuple[str, int, int]]:
        """The item keys of batch ``iteration`` (what :meth:`__next__` will load)."""
        return self.sampler.batch(iteration)

    def close(self) -> None:
        """Stop the worker processes now (a later ``next`` starts them again).

        Dropping the iterator alone leaves the shutdown to garbage collection, which can
        run while the interpreter tears down and warn from ``__del__``.
        """
        it, self._it = self._it, None
        shutdown = getattr(it, "_shutdown_workers", None)  # what the iterator's __del__ calls
        if shutdown is None:
            return
        try:
            shutdown()
        except RuntimeError as exc:
            # e.g. "worker killed by signal: Aborted": a worker can abort on its way out
            # (seen with forked and with spawned workers in the full test suite; the cause
            # is not known). Every batch asked for was delivered, so nothing is lost; say
            # so, go on.
            warnings.warn(
                f"MixedBatchLoader.close, stopping the workers: {exc} Every batch asked for "
                "had been delivered.",
                RuntimeWarning,
                stacklevel=2,
            )

    def state_dict(self) -> dict:
        """Plain-int state: the next iteration, the streams' epoch and position, and what
        the sequence depends on (checked by :meth:`load_state_dict`)."""
        s = self.sampler
        return {
            "iteration": self._iteration,
            **s.positions(self._iteration),
            "seed": s.seed,
            "batch_size": s.batch_size,
            "rgbd_per_batch": s.rgbd_per_batch,
            "mixing": s.mixing,
            "n_instances": s.n_instances,
            "n_shapes": s.n_shapes,
            "world_size": s.world_size,
        }

    def load_state_dict(self, state: dict) -> None:
        """Continue from a :meth:`state_dict`: the next batches are those an uninterrupted
        run would have given.

        Raises:
            InputError: the state came from another seed, batch composition or dataset
                size (the sequence could not continue); a missing key.
        """
        s = self.sampler
        mine = {
            "seed": s.seed,
            "batch_size": s.batch_size,
            "rgbd_per_batch": s.rgbd_per_batch,
            "mixing": s.mixing,
            "n_instances": s.n_instances,
            "n_shapes": s.n_shapes,
        }
        state = {"mixing": "fixed", **state}  # states saved before random mixing
        if "iteration" not in state:
            raise InputError(f"loader state: no 'iteration' key (keys: {sorted(state)})")
        diff = {k: (state.get(k), v) for k, v in mine.items() if state.get(k) != v}
        if diff:
            raise InputError(
                "loader state does not match this loader (saved, now): "
                + ", ".join(f"{k} {a} vs {b}" for k, (a, b) in diff.items())
                + "; the data or the batch settings changed since the checkpoint"
            )
        if state.get("world_size", s.world_size) != s.world_size:
            warnings.warn(
                f"loader state saved with world_size={state['world_size']}, resumed with "
                f"{s.world_size}: each rank continues at iteration {state['iteration']} of its "
                "new shard, not the exact sequence of the interrupted run",
                stacklevel=2,
            )
        self._iteration = _check_int("iteration", state["iteration"], 0)
        self._it = None
