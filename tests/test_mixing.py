"""Mixed batches: composition, determinism, resume, rank sharding, DataLoader workers."""

import pytest
import torch
from torch.utils.data import Dataset

from cass.datasets.generate import GenerateConfig, generate
from cass.datasets.instances import InstanceDataset
from cass.datasets.mixing import SHAPE, MixedBatchLoader, MixedBatchSampler, collate_mixed
from cass.datasets.oversample import RepeatedItems
from cass.datasets.shape_set import ShapeCloudDataset
from cass.errors import InputError
from cass.geometry.projection import Intrinsics

SMALL = Intrinsics(577.5 / 2, 577.5 / 2, 159.5, 119.5, 320, 240)


class Keyed(Dataset):
    """A stand-in dataset: the item records its key (index, epoch seed)."""

    def __init__(self, n: int, shape: bool = False):
        self.n, self.shape = n, shape

    def __len__(self):
        return self.n

    def __getitem__(self, key):
        index, seed = key
        t = torch.tensor([index, seed], dtype=torch.int64)
        if self.shape:
            return {"shapes": t.float().expand(5, 2), "shape_class_id": t[0]}
        return {"key": t, "frame": f"f{index}"}


def keys(batch, name="key"):
    return [tuple(k) for k in batch[name].tolist()]


def test_composition_and_collate():
    loader = MixedBatchLoader(Keyed(10), Keyed(7, shape=True), batch_size=8, rgbd_per_batch=3)
    batch = next(loader)
    assert batch["key"].shape == (3, 2) and batch["frame"] == [f"f{k}" for k, _ in keys(batch)]
    assert batch["shapes"].shape == (5, 5, 2) and batch["shape_class_id"].shape == (5,)
    assert MixedBatchSampler(10, 7, 8).rgbd_per_batch == 4  # half by default
    only_rgbd = MixedBatchLoader(Keyed(10), None, batch_size=4, rgbd_per_batch=4)
    b = next(only_rgbd)
    assert "shapes" not in b and b["key"].shape == (4, 2)
    assert set(collate_mixed([Keyed(3, True)[(0, 0)]])) == {"shapes", "shape_class_id"}


def test_epochs_are_permutations_and_items_change_seed_per_epoch():
    loader = MixedBatchLoader(Keyed(12), Keyed(9, shape=True), batch_size=6, rgbd_per_batch=4)
    seen = [k for _ in range(6) for k in keys(next(loader))]  # 24 instances = 2 epochs
    first, second = seen[:12], seen[12:]
    assert sorted(i for i, _ in first) == list(range(12))
    assert sorted(i for i, _ in second) == list(range(12))
    assert [i for i, _ in first] != [i for i, _ in second]  # a new order each epoch
    assert len({s for _, s in first}) == 1 and {s for _, s in first} != {s for _, s in second}


def test_determinism_under_a_seed():
    def run(seed):
        loader = MixedBatchLoader(Keyed(11), Keyed(5, shape=True), batch_size=4, seed=seed)
        return [(keys(b), b["shapes"].tolist()) for b in (next(loader) for _ in range(8))]

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_resume_from_state_gives_the_same_next_batches():
    make = lambda: MixedBatchLoader(Keyed(13), Keyed(6, shape=True), batch_size=5, seed=2)  # noqa: E731
    full = make()
    batches = [next(full) for _ in range(9)]
    part = make()
    for _ in range(4):
        next(part)
    state = part.state_dict()
    assert state["iteration"] == 4
    assert (state["instance_epoch"], state["instance_position"]) == divmod(4 * 2, 13)
    assert (state["shape_epoch"], state["shape_position"]) == divmod(4 * 3, 6)
    resumed = make()
    resumed.load_state_dict(state)
    for b in batches[4:]:
        nb = next(resumed)
        assert keys(nb) == keys(b) and torch.equal(nb["shapes"], b["shapes"])
    assert resumed.state_dict()["iteration"] == 9
    with pytest.raises(InputError, match="seed 2 vs 5"):
        MixedBatchLoader(Keyed(13), Keyed(6, True), batch_size=5, seed=5).load_state_dict(state)
    with pytest.raises(InputError, match="n_instances 13 vs 14"):
        MixedBatchLoader(Keyed(14), Keyed(6, True), batch_size=5, seed=2).load_state_dict(state)


@pytest.mark.parametrize("n, world", [(12, 3), (10, 4)])
def test_rank_shards_are_disjoint_and_cover_the_data(n, world):
    per_rank = -(-n // world)
    shards = []
    for rank in range(world):
        s = MixedBatchSampler(n, n, batch_size=2, rgbd_per_batch=1, rank=rank, world_size=world)
        epoch = [s.batch(i)[0][1] for i in range(per_rank)]  # one epoch of this rank's stream
        shards.append(epoch)
        shapes = [s.batch(i)[1] for i in range(per_rank)]
        assert all(k[0] == SHAPE for k in shapes)
    flat = [i for shard in shards for i in shard]
    assert set(flat) == set(range(n))  # covering
    assert len(flat) - len(set(flat)) == per_rank * world - n  # disjoint but for the padding
    if n % world == 0:
        assert all(not set(a) & set(b) for j, a in enumerate(shards) for b in shards[j + 1 :])


def test_bad_arguments():
    with pytest.raises(InputError, match="rank=2"):
        MixedBatchSampler(5, 5, rank=2, world_size=2)
    with pytest.raises(InputError, match="more than batch_size"):
        MixedBatchSampler(5, 5, batch_size=4, rgbd_per_batch=5)
    with pytest.raises(InputError, match="no shapes"):
        MixedBatchLoader(Keyed(5), None, batch_size=4, rgbd_per_batch=2)
    finite = MixedBatchLoader(Keyed(5), Keyed(5, True), batch_size=2, iterations=3)
    assert len(list(finite)) == 3


@pytest.fixture(scope="module")
def real(tmp_path_factory):
    root = tmp_path_factory.mktemp("mixing")
    cfg = GenerateConfig(
        out=str(root),
        split="train",
        frames=3,
        seed=1,
        noise=False,
        frames_per_scene=3,
        intrinsics=SMALL,
        instances=2,
    )
    generate(cfg, progress=False)
    instances = InstanceDataset(
        root, "train", crop_size=32, n_points=64, n_model_points=96, augment=True
    )
    shapes = ShapeCloudDataset(["mug", "bowl"], n_per_category=3, m=96)
    return instances, shapes


def test_real_batches_match_the_interface_and_are_the_same_with_workers(real):
    instances, shapes = real
    kw = dict(batch_size=8, rgbd_per_batch=4, seed=7)
    serial = MixedBatchLoader(instances, shapes, **kw)
    batches = [next(serial) for _ in range(3)]
    b = batches[0]
    expect = {
        "rgb": ((4, 3, 32, 32), torch.float32),
        "choose": ((4, 64), torch.int64),
        "points": ((4, 64, 3), torch.float32),
        "border": ((4, 64, 4), torch.float32),
        "class_id": ((4,), torch.int64),
        "model_points": ((4, 96, 3), torch.float32),
        "R": ((4, 3, 3), torch.float32),
        "t": ((4, 3), torch.float32),
        "size": ((4, 3), torch.float32),
        "symmetric": ((4,), torch.bool),
        "instance_id": ((4,), torch.int64),
        "bbox": ((4, 4), torch.int64),
        "shapes": ((4, 96, 3), torch.float32),
        "shape_class_id": ((4,), torch.int64),
    }
    for k, (shape, dtype) in expect.items():
        assert b[k].shape == shape and b[k].dtype == dtype, k
    assert len(b["frame"]) == 4 and set(b) == set(expect) | {"frame"}
    # the items are those of their keys, whoever loads them
    for j, (_, index, seed) in enumerate(serial.batch_keys(0)[:4]):
        assert torch.equal(b["rgb"][j], instances[(index, seed)]["rgb"])
    parallel = MixedBatchLoader(instances, shapes, num_workers=2, **kw)
    for ref in batches:
        got = next(parallel)
        for k in expect:
            assert torch.equal(got[k], ref[k]), k
        assert got["frame"] == ref["frame"]
    parallel.close()


def test_spawned_workers_give_the_same_batches(real):
    """Clean worker processes (spawn) receive the datasets by pickling."""
    instances, shapes = real
    kw = dict(batch_size=6, rgbd_per_batch=3, seed=3)
    serial = MixedBatchLoader(instances, shapes, **kw)
    spawned = MixedBatchLoader(instances, shapes, num_workers=1, mp_context="spawn", **kw)
    for _ in range(2):
        a, b = next(serial), next(spawned)
        assert all(torch.equal(a[k], b[k]) for k in a if torch.is_tensor(a[k]))
    spawned.close()
    with pytest.raises(InputError, match="mp_context"):
        MixedBatchLoader(instances, shapes, mp_context="threads")


def test_close_turns_a_worker_dying_on_shutdown_into_a_warning(real):
    instances, shapes = real
    loader = MixedBatchLoader(instances, shapes, batch_size=4, rgbd_per_batch=2, seed=1)
    next(loader)

    class DiesOnShutdown:
        def _shutdown_workers(self):
            raise RuntimeError("DataLoader worker (pid 1) is killed by signal: Aborted.")

    loader._it = DiesOnShutdown()
    with pytest.warns(RuntimeWarning, match="killed by signal.*Every batch"):
        loader.close()
    assert loader._it is None
    assert next(loader)["rgb"].shape[0] == 2  # a later next starts again


def test_repeated_items_draw_chosen_items_more_often_with_fresh_seeds():
    view = RepeatedItems(Keyed(4), [1, 3, 1, 2])
    assert len(view) == 7
    got = [tuple(view[(i, 11)]["key"].tolist()) for i in range(7)]
    assert [g[0] for g in got] == [0, 1, 1, 1, 2, 3, 3]
    assert got[0] == (0, 11) and got[1] == (1, 11) and got[4] == (2, 11)  # copy 0: as is
    assert len({g[1] for g in got[1:4]}) == 3 and got[5][1] != got[6][1]  # copies differ
    assert got == [tuple(view[(i, 11)]["key"].tolist()) for i in range(7)]  # deterministic
    ones = RepeatedItems(Keyed(3), [1, 1, 1])
    assert [ones[(i, 5)]["key"].tolist() for i in range(3)] == [[i, 5] for i in range(3)]
    with pytest.raises(InputError, match="repeats"):
        RepeatedItems(Keyed(3), [1, 0, 1])
    with pytest.raises(InputError, match="repeats"):
        RepeatedItems(Keyed(3), [1, 1])
    with pytest.raises(IndexError):
        view[(7, 0)]


def test_random_mixing_varies_the_split_covers_both_streams_and_resumes():
    from cass.datasets import mixing

    sampler = MixedBatchSampler(13, 11, 8, 4, seed=3, mixing="random")
    counts = [sampler.rgbd_count(i) for i in range(400)]
    assert len(set(counts)) > 3 and 0 <= min(counts) and max(counts) <= 8
    assert abs(sum(counts) / len(counts) - 4) < 0.5  # places are instances with p = 4 / 8
    # the streams advance by exactly what each batch took, so each epoch is a permutation
    batches = [sampler.batch(i) for i in range(40)]
    rgbd = [k for b in batches for k in b if k[0] != SHAPE]
    shapes = [k for b in batches for k in b if k[0] == SHAPE]
    assert len(rgbd) + len(shapes) == 40 * 8
    assert sorted(i for _, i, _ in rgbd[:13]) == list(range(13))
    assert sorted(i for _, i, _ in shapes[:11]) == list(range(11))
    # a chunk boundary does not break the prefix sums
    far = mixing._COUNT_CHUNK + 5
    assert sampler.rgbd_start(far) == sum(sampler.rgbd_count(i) for i in range(far))
    # a resumed loader continues with the batches of an uninterrupted one
    a = MixedBatchLoader(Keyed(13), Keyed(11, shape=True), 8, 4, seed=3, mixing="random")
    seq = [next(a) for _ in range(6)]
    b = MixedBatchLoader(Keyed(13), Keyed(11, shape=True), 8, 4, seed=3, mixing="random")
    for _ in range(3):
        next(b)
    c = MixedBatchLoader(Keyed(13), Keyed(11, shape=True), 8, 4, seed=3, mixing="random")
    c.load_state_dict(b.state_dict())
    for want in seq[3:]:
        got = next(c)
        assert keys(got) == keys(want) if "key" in want else "key" not in got
    with pytest.raises(InputError, match="fixed"):
        c.load_state_dict({**b.state_dict(), "mixing": "fixed"})
    with pytest.raises(InputError, match="mixing"):
        MixedBatchSampler(13, 11, 8, 4, mixing="sometimes")
