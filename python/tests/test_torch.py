"""DataLoader: the same batches with 0 or 2 workers (fork and spawn),
set_epoch reaching persistent workers, samplers refused by torch itself,
and torchrun ranks that split an epoch disjointly and together cover it."""

import concurrent.futures
import copy
import gc
import json
import multiprocessing
import os
import pathlib
import pickle
import subprocess
import sys
import threading
import warnings

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

import saqa
import saqa.torch

SIZE = (96, 54)
# A 40-item epoch (one task drawn twice a sample), which the tests read whole.
EPOCH = {"tasks": ["SP-02"], "per_sample": 2}


# Tests of segment recycling, which is on only where its accounting is verified.
RECYCLING = pytest.mark.skipif(
    not saqa.torch.recycling_supported(),
    reason=f"torch {torch.__version__}: workers recycle no segments before torch "
    + ".".join(map(str, saqa.torch.RECYCLE_FROM)),
)


def make(db, **kw):
    return saqa.torch.TorchDataset(db, "train", seed=2, image_size=SIZE, **{**EPOCH, **kw})


def ids_of(ds):
    """The ids of a dataset's items by index: its epoch in order."""
    return [ds[i]["id"] for i in range(len(ds))]


def run_epochs(db, workers, context):
    ds = make(db, batch_size=3)  # 14 batches, the last of one item
    dl = DataLoader(
        ds,
        batch_size=3,
        num_workers=workers,
        multiprocessing_context=context,
        persistent_workers=workers > 0,
        collate_fn=saqa.torch.collate,
    )
    out = []
    for epoch in (0, 1):
        ds.set_epoch(epoch)
        ids, images, points, small = [], [], [], []
        for batch in dl:
            ids += batch["id"]
            images.append(batch["images"])
            points += batch["points"]
            small.append([batch[k] for k in ("intrinsics", "camera_from_ego", "num_points")])
        out.append((ids, torch.cat(images), points, small))
    return out


@pytest.mark.parametrize("workers,context,strategy", [
    (2, "fork", "file_descriptor"), (2, "spawn", "file_descriptor"), (2, "fork", "file_system"),
])
def test_workers_give_the_same_batches_as_the_main_process(db, workers, context, strategy):
    base = run_epochs(db, 0, None)
    before = torch.multiprocessing.get_sharing_strategy()
    torch.multiprocessing.set_sharing_strategy(strategy)
    try:
        got = run_epochs(db, workers, context)
    finally:
        torch.multiprocessing.set_sharing_strategy(before)
    for (ids0, img0, pts0, small0), (ids1, img1, pts1, small1) in zip(base, got):
        assert ids0 == ids1
        assert torch.equal(img0, img1)
        assert len(pts0) == len(pts1) and all(torch.equal(a, b) for a, b in zip(pts0, pts1))
        for a, b in zip(small0, small1):
            assert all(x.dtype == y.dtype and torch.equal(x, y) for x, y in zip(a, b))
    # Persistent workers saw set_epoch: epoch 1 is epoch 1's items, not epoch 0's again.
    assert got[0][0] != got[1][0]
    native = saqa.SaqaDataset(db, "train", seed=2, image_size=SIZE, **EPOCH)
    native.set_epoch(1)
    assert got[1][0] == ids_of(native)


def _decoded_into_shared_memory(items):
    return isinstance(saqa.torch._batch_array(items), torch.Tensor)


def test_workers_decode_batches_straight_into_shared_memory(db):
    """In a worker the batch tensor is the shared-memory one the images were
    decoded into (nothing is copied to send it); in the main process it is
    the recycled native buffer."""
    flags = {}
    for workers in (0, 1):
        dl = DataLoader(make(db, per_sample=1, batch_size=4), batch_size=4, num_workers=workers,
                        collate_fn=_decoded_into_shared_memory)
        flags[workers] = list(dl)
    assert flags == {0: [False] * 5, 1: [True] * 5}
    # A map-style part of the epoch (torch's Subset) is decoded the same way.
    part = torch.utils.data.Subset(make(db), range(8))
    assert list(DataLoader(part, batch_size=4, num_workers=1, collate_fn=_decoded_into_shared_memory)) == [True, True]


def _segment(tensor):
    """The shared-memory file (its inode) a tensor received from a worker maps."""
    fd, _ = tensor.untyped_storage()._share_fd_cpu_()
    return os.fstat(fd).st_ino


@RECYCLING
def test_workers_recycle_the_segments_of_batches_the_main_process_freed(db):
    """A worker decodes into the shared segment of a batch the main process
    has dropped instead of a fresh one (whose pages cost more than decoding)."""
    dl = DataLoader(make(db, batch_size=2), batch_size=2, num_workers=1, collate_fn=saqa.torch.collate)
    segments = [_segment(batch["images"]) for batch in dl]
    assert len(segments) == 20
    assert len(set(segments)) <= 4  # the segments a worker keeps


def _collate_then_add(items):
    # A user's collate_fn that builds its own dict around saqa's.
    return {**saqa.torch.collate(items), "extra": 1}


def _collate_then_split(items):
    # A user's collate_fn that hands on per-item views of saqa's batch.
    batch = saqa.torch.collate(items)
    return {"id": batch["id"], "images": list(batch["images"].unbind(0))}


def _collate_as_parameter(items):
    # A tensor subclass (as torchvision's tv_tensors.Image is).
    batch = saqa.torch.collate(items)
    batch["images"] = torch.nn.Parameter(batch["images"], requires_grad=False)
    return batch


def _collate_as_storage(items):
    # The bare storage, to rebuild views from in the main process.
    batch = saqa.torch.collate(items)
    batch["images"] = (batch["images"].untyped_storage(), tuple(batch["images"].shape))
    return batch


_previous = None


def _collate_with_the_previous_batch(items):
    # Sends each batch's images twice: with it and with the next batch.
    global _previous
    batch = saqa.torch.collate(items)
    batch["previous"] = _previous if _previous is not None else (batch["id"], batch["images"])
    _previous = (batch["id"], batch["images"])
    return batch


def _images(batch):
    images = batch["images"]
    if isinstance(images, tuple):
        storage, shape = images
        return torch.empty(0, dtype=torch.uint8).set_(storage).view(shape)
    return images


def _reference_images(db, **kw):
    reference = {}
    for batch in DataLoader(make(db, batch_size=2, **kw), batch_size=2, collate_fn=saqa.torch.collate):
        for id, images in zip(batch["id"], batch["images"]):
            reference[id] = images.clone()
    return reference


@pytest.mark.parametrize(
    "collate",
    [saqa.torch.collate, _collate_then_add, _collate_then_split, _collate_as_parameter, _collate_as_storage],
)
def test_a_batch_the_main_process_holds_is_never_overwritten(db, collate):
    """Recycling waits until the main process has freed everything on a
    segment: views of 20 batches kept past their batch (more than a worker
    keeps segments) still hold their own pixels, whatever the collate_fn."""
    reference = _reference_images(db)
    kept = []
    for batch in DataLoader(make(db, batch_size=2), batch_size=2, num_workers=1, collate_fn=collate):
        kept.append((batch["id"][1], _images(batch)[1][2:4]))  # the batch itself is dropped
    assert len(kept) == 20
    for id, view in kept:
        assert torch.equal(view, reference[id][2:4])


@RECYCLING
def test_a_segment_sent_twice_is_recycled_only_when_both_copies_are_freed(db):
    reference = _reference_images(db)
    kept = []
    # Two workers running ahead: a worker's previous batch has often been
    # freed by the main process while its second copy is still on the way.
    dl = DataLoader(make(db, batch_size=1), batch_size=1, num_workers=2, prefetch_factor=4,
                    collate_fn=_collate_with_the_previous_batch)
    for step, batch in enumerate(dl):
        ids, images = batch["previous"]
        assert torch.equal(images[0], reference[ids[0]])
        if step % 2 == 0:
            kept.append((ids[0], images[0][2:4]))  # the second copy, kept past the first's release
    for id, view in kept:
        assert torch.equal(view, reference[id][2:4])


PROTOCOL = """
import pickle
from multiprocessing.reduction import ForkingPickler
import torch
from torch.multiprocessing import reductions
import saqa.torch

segments = saqa.torch._segments()  # as in a DataLoader worker
array = segments.acquire((2, 3))
array[:] = 7
messages = [ForkingPickler.dumps(array.base) for _ in range(2)]  # the segment sent twice
del array
[slot] = [k for k in range(segments.CAPACITY) if segments.storages[k] is not None]
free = [segments._free(slot)]
reductions.shared_cache.clear()  # unpickle as another process would: a storage of its own
first = pickle.loads(messages[0])
del first
free.append(segments._free(slot))
reductions.shared_cache.clear()
second = pickle.loads(messages[1])
assert second.tolist() == [[7] * 3] * 2
del second
free.append(segments._free(slot))
storage = segments.acquire((2, 3)).base.untyped_storage()  # e.g. returned by a collate_fn
free.append(segments._free(slot))
del storage
free.append(segments._free(slot))
print(json.dumps(free))
"""


@RECYCLING
def test_a_segment_is_taken_while_a_copy_is_on_its_way_or_its_storage_is_held():
    """Freeing the first of two received copies of a segment does not free
    it while the second is on its way (or held); in the worker, holding the
    segment's storage object (no tensor on it) keeps it taken too."""
    p = subprocess.run([sys.executable, "-c", "import json\n" + PROTOCOL], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert json.loads(p.stdout) == [False, False, True, False, True]


_HELD: list = []


def _free_what_was_inherited():
    _HELD.clear()
    gc.collect()


@RECYCLING
def test_a_process_forked_from_the_main_process_releases_nothing_it_inherited(db):
    """A child forked while the main process holds batches (say a
    validation DataLoader's workers) inherits their finalizers; its copies
    going away must not hand the segments back to the worker."""
    reference = _reference_images(db)
    it = iter(DataLoader(make(db, batch_size=2), batch_size=2, num_workers=1,
                         persistent_workers=True, collate_fn=saqa.torch.collate))
    _HELD[:] = [next(it) for _ in range(4)]  # held only there, so the child frees them
    child = multiprocessing.get_context("fork").Process(target=_free_what_was_inherited)
    child.start()
    child.join()
    assert child.exitcode == 0
    for _ in it:  # the worker goes on making batches, in free segments only
        pass
    try:
        for batch in _HELD:
            for id, images in zip(batch["id"], batch["images"]):
                assert torch.equal(images, reference[id]), id
    finally:
        _HELD.clear()


class _InHalves(torch.utils.data.Dataset):
    """A wrapper that makes the two halves of each batch in two threads."""

    def __init__(self, inner):
        self.inner, self.threads = inner, None

    def __len__(self):
        return len(self.inner)

    def __getitems__(self, indices):
        if self.threads is None:
            self.threads = concurrent.futures.ThreadPoolExecutor(2)
        h = len(indices) // 2
        a, b = self.threads.map(self.inner.__getitems__, [indices[:h], indices[h:]])
        return [dict(it, images=[img.copy() for img in it["images"]]) for it in a + b]


def _switch_often(_):
    sys.setswitchinterval(1e-6)


@pytest.mark.slow
@RECYCLING
def test_threads_making_batches_in_one_worker_never_share_a_segment(db):
    ds = _InHalves(make(db, per_sample=8))  # 160 items
    reference = _reference_images(db, per_sample=8)
    wrong = []
    for _ in range(2):
        dl = DataLoader(ds, batch_size=8, num_workers=1, collate_fn=saqa.torch.collate,
                        worker_init_fn=_switch_often)  # threads switch often: races show
        for batch in dl:
            wrong += [id for id, images in zip(batch["id"], batch["images"]) if not torch.equal(images, reference[id])]
    assert wrong == []


FILE_SYSTEM = """
import os
import torch
from torch.utils.data import DataLoader
import saqa, saqa.torch

def files():
    return len([f for f in os.listdir("/dev/shm") if f.startswith("torch_")])

if __name__ == "__main__":
    torch.multiprocessing.set_sharing_strategy("file_system")
    ds = saqa.torch.TorchDataset(saqa.Source(), "train", seed=2, image_size=(96, 54), tasks=["SP-02"], per_sample=2, batch_size=4)
    dl = DataLoader(ds, batch_size=4, num_workers=2, collate_fn=saqa.torch.collate)
    counts = []
    for epoch in range(3):  # new workers every epoch
        for batch in dl:
            pass
        del batch
        counts.append(files())
    print(counts)
"""


@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="no /dev/shm")
@RECYCLING
def test_workers_leave_no_shared_memory_behind_under_the_file_system_strategy(tmp_path):
    """A worker exits through os._exit, so its kept segments are freed by a
    multiprocessing finalizer; torch's shm manager would otherwise keep them
    until the main process exits (an epoch's worth every epoch)."""
    script = tmp_path / "file_system.py"
    script.write_text(FILE_SYSTEM)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    counts = json.loads(p.stdout)
    assert counts[0] == counts[1] == counts[2], counts


FILE_SYSTEM_BREAK = """
import gc, os, sys
import torch
from torch.utils.data import DataLoader
import saqa, saqa.torch

def shm_bytes():
    return sum(os.path.getsize("/dev/shm/" + f) for f in os.listdir("/dev/shm") if f.startswith("torch_"))

if __name__ == "__main__":
    torch.multiprocessing.set_sharing_strategy("file_system")
    ds = saqa.torch.TorchDataset(saqa.Source(), "train", seed=2, image_size=(96, 54), tasks=["SP-02"], per_sample=2, batch_size=4)
    dl = DataLoader(ds, batch_size=4, num_workers=2, collate_fn=sys.modules["saqa.torch"].collate)
    held = []
    for epoch in range(6):  # new workers every epoch, each stopped early
        for batch in dl:
            break
        del batch
        gc.collect()
        held.append(shm_bytes())
    print(held)
"""


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="no /dev/shm")
def test_breaking_out_of_epochs_leaves_no_shared_memory_behind_under_the_file_system_strategy(tmp_path):
    """Under the file_system strategy every batch sent holds a /dev/shm file
    until it is received; after a `break` the batches still on their way are
    never received, so a worker gives their files up when it exits (torch
    would keep them until the main process exits: a few batches per epoch)."""
    script = tmp_path / "file_system_break.py"
    script.write_text(FILE_SYSTEM_BREAK)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    held = json.loads(p.stdout)
    # What the main process keeps (none of it a batch: one is > 300 kB) is
    # the same from one epoch to the next.
    assert held[1:] == held[:1] * 5 and held[0] < 4096, held


FILE_SYSTEM_KILL = """
import gc, os, signal, sys, time
import torch
from torch.utils.data import DataLoader
import saqa, saqa.torch

if __name__ == "__main__":
    torch.multiprocessing.set_sharing_strategy("file_system")
    ds = saqa.torch.TorchDataset(saqa.Source(), "train", seed=2, image_size=(96, 54), tasks=["SP-02"], per_sample=2, batch_size=4)
    dl = DataLoader(ds, batch_size=4, num_workers=2, collate_fn=saqa.torch.collate)
    it = iter(dl)
    batch = next(it)
    killed, survivor = [w.pid for w in it._workers]
    time.sleep(2)  # both workers have batches on their way
    os.kill(killed, signal.SIGKILL)
    try:
        for batch in it:
            pass
    except RuntimeError:
        pass
    del batch, it
    gc.collect()
    print(len([f for f in os.listdir("/dev/shm") if f.startswith(f"torch_{survivor}_")]))
"""


@pytest.mark.slow
@pytest.mark.skipif(not os.path.isdir("/dev/shm"), reason="no /dev/shm")
def test_a_killed_worker_leaves_none_of_the_other_workers_shared_memory_behind(tmp_path):
    """When one worker is SIGKILLed the DataLoader shuts the other down; that
    one still gives back its unreceived sends under the file_system strategy
    (the killed one's files stay until the main process exits: nothing can
    give them back)."""
    script = tmp_path / "file_system_kill.py"
    script.write_text(FILE_SYSTEM_KILL)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr
    assert p.stdout.strip().splitlines()[-1] == "0", p.stdout + p.stderr


@RECYCLING
def test_a_release_that_runs_inside_another_does_not_deadlock():
    """The garbage collector can free a leased storage while a release is
    under way in the same thread (an allocation in it starts a collection)."""
    counts = torch.zeros((2, 4), dtype=torch.int64)

    def nested():
        with saqa.torch._RELEASE_LOCK:  # a release under way
            saqa.torch._release(counts, 1, os.getpid())

    thread = threading.Thread(target=nested, daemon=True)
    thread.start()
    thread.join(timeout=30)
    assert not thread.is_alive(), "the nested release waits for itself"
    assert counts[1].tolist() == [0, 1, 0, 0]


def _reversed(items):
    return saqa.torch.collate(items[::-1])


def _flipped(items):
    for it in items:
        it["images"] = [img[:, ::-1] for img in it["images"]]
    return saqa.torch.collate(items)


def _first_repeated(items):
    return saqa.torch.collate([items[0]] * len(items))


@pytest.mark.parametrize("workers", [0, 1])
@pytest.mark.parametrize(
    "collate,expected",
    [(_reversed, lambda r: r), (_flipped, lambda r: r.flip(2)), (_first_repeated, lambda r: r)],
)
def test_collate_keeps_images_with_their_items_after_a_user_reorders_them(db, workers, collate, expected):
    """collate hands a native batch's buffer on as is only while the images
    are still its consecutive views in order; otherwise it stacks them."""
    reference = _reference_images(db, per_sample=1)
    n = 0
    for batch in DataLoader(make(db, per_sample=1, batch_size=2), batch_size=2, num_workers=workers, collate_fn=collate):
        for id, images in zip(batch["id"], batch["images"]):
            assert torch.equal(images, expected(reference[id])), id
            n += 1
    assert n == 20


def test_collate_shapes(db):
    ds = make(db)
    items = ds.__getitems__(range(3))
    batch = saqa.torch.collate(items)
    # A native batch's images are views of one array: collate does not copy them.
    assert batch["images"].data_ptr() == items[0]["images"][0].__array_interface__["data"][0]
    separate = saqa.torch.collate([ds[i] for i in range(3)])
    assert torch.equal(separate["images"], batch["images"])
    assert batch["images"].shape == (3, 6, SIZE[1], SIZE[0], 3) and batch["images"].dtype == torch.uint8
    assert batch["intrinsics"].shape == (3, 6, 3, 3)
    assert batch["camera_from_ego"].shape == (3, 6, 4, 4)
    assert [p.shape[1] for p in batch["points"]] == [4, 4, 4]
    assert batch["num_points"].tolist() == [len(p) for p in batch["points"]]


def test_without_a_process_group_ranks_keep_their_own_lengths_unless_asked(db):
    a = make(db, rank=0, world_size=3, tasks=["SP-02"])
    assert not a.even and len(a) == len(a.dataset)
    assert make(db, rank=0, world_size=3, even=False).even is False


def test_the_dataloader_itself_refuses_a_distributed_sampler_shuffle_or_batch_sampler(db):
    """The dataset already divides and shuffles each epoch: a DistributedSampler
    would divide it again (each rank a 1/world_size^2 share). It is iterable,
    so torch's DataLoader refuses any sampler of its own accord."""
    ds = make(db, rank=0, world_size=2, batch_size=2)
    refused = [
        {"sampler": torch.utils.data.DistributedSampler(ds, num_replicas=2, rank=0)},
        {"shuffle": True},
        {"batch_sampler": torch.utils.data.BatchSampler(range(len(ds)), 2, False)},
    ]
    for kw in refused:
        with pytest.raises(ValueError, match="IterableDataset: expected unspecified"):
            DataLoader(ds, **kw)
    # Iterating is this rank's epoch in order, as indexing it is.
    ids = [id for batch in DataLoader(ds, batch_size=2, collate_fn=saqa.torch.collate) for id in batch["id"]]
    assert ids == ids_of(ds) and len(ids) == len(ds) == 20
    # A map-style part of one's own (torch's Subset) takes a sampler.
    part = torch.utils.data.Subset(ds, range(4))
    got = [id for batch in DataLoader(part, batch_size=2, sampler=[3, 2, 1, 0], collate_fn=saqa.torch.collate) for id in batch["id"]]
    assert got == [ds[i]["id"] for i in (3, 2, 1, 0)]


@pytest.mark.parametrize("workers", [1, 2])
def test_workers_give_the_epoch_in_order_for_any_batch_size(db, workers):
    """Worker w of n serves batches w, w + n, ...: the DataLoader's batches are
    the epoch's in order, a short last batch included (40 = 7 * 6 - 2)."""
    ds = make(db, batch_size=6)
    dl = DataLoader(ds, batch_size=6, num_workers=workers, collate_fn=saqa.torch.collate)
    batches = [batch["id"] for batch in dl]
    assert [len(b) for b in batches] == [6] * 6 + [4]
    assert sum(batches, []) == ids_of(ds)
    assert len(dl) == 7


def test_workers_need_the_dataloaders_batch_size(db):
    """Without it a worker cannot tell which items its batches hold; it says
    so, and the error reaches the main process as a saqa.SaqaError."""
    with pytest.raises(saqa.SaqaError, match="needs batch_size=, the DataLoader's batch size"):
        next(iter(DataLoader(make(db), batch_size=4, num_workers=1)))
    with pytest.raises(saqa.SaqaError, match="batch_size 0: expected a whole number >= 1"):
        make(db, batch_size=0)
    # The main process needs none: the items come one by one, in order.
    ids = [id for batch in DataLoader(make(db), batch_size=4, collate_fn=saqa.torch.collate) for id in batch["id"]]
    assert ids == ids_of(make(db))


@pytest.mark.parametrize("copy_of", [copy.deepcopy, lambda ds: pickle.loads(pickle.dumps(ds))], ids=["deepcopy", "pickle"])
def test_a_copied_dataset_still_reaches_its_persistent_forked_workers(db, copy_of):
    """A copy has an epoch of its own, shared again, so set_epoch on it
    reaches the workers forked from it."""
    ds = copy_of(make(db, per_sample=1, batch_size=4))
    dl = DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context="fork", persistent_workers=True,
                    collate_fn=saqa.torch.collate)
    served = []
    for epoch in (0, 1, 2):
        ds.set_epoch(epoch)
        served.append({e for batch in dl for e in batch["epoch"]})
    assert served == [{0}, {1}, {2}]


def test_set_epoch_keeps_every_epoch_the_loader_takes(db):
    ds = make(db, per_sample=1)
    for epoch in (0, 2**63 - 1, 2**63, np.uint64(2**63 + 5), 2**64 - 1):
        ds.set_epoch(epoch)
        assert ds.epoch == int(epoch) and ds[0]["epoch"] == int(epoch)
    with pytest.raises(saqa.SaqaError, match="epoch 18446744073709551616: over the largest whole number"):
        ds.set_epoch(2**64)
    assert ds.epoch == 2**64 - 1


def test_batch_size_set_after_construction_is_checked_too(db):
    ds = make(db)
    refused = [(-3, "batch_size -3: expected a whole number >= 0"), (0, "batch_size 0: expected a whole number >= 1"),
               (2.5, "batch_size 2.5: expected a whole number >= 0, not float"), (True, "not bool")]
    for value, message in refused:
        with pytest.raises(saqa.SaqaError, match=message):
            ds.batch_size = value
    ds.batch_size = np.int64(4)
    assert ds.batch_size == 4 and type(ds.batch_size) is int


def _collate_and_warnings(items):
    # The warnings collate gives in the worker, handed back with the batch.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        batch = saqa.torch.collate(items)
    batch["warnings"] = [str(w.message) for w in caught]
    return batch


def test_a_dataloader_batch_size_other_than_the_datasets_warns(db):
    """With the same batch size (and the epoch's short last batch) collate
    warns of nothing; with another, every item still comes, and it warns."""
    epoch = sorted(ids_of(make(db)))
    for size, loader_size, warned in ((6, 6, False), (4, 6, True), (4, 2, True)):
        batches = list(DataLoader(make(db, batch_size=size), batch_size=loader_size, num_workers=1,
                                  collate_fn=_collate_and_warnings))
        assert sorted(id for batch in batches for id in batch["id"]) == epoch
        said = [w for batch in batches for w in batch["warnings"]]
        assert bool(said) == warned, (size, loader_size, said)
        assert all(f"TorchDataset(batch_size={size}): give the dataset the DataLoader's batch size" in w for w in said)


def test_a_saqa_error_pickles_as_itself():
    """A DataLoader worker sends its error to the main process pickled: the
    class is found by its public name, and the message is kept."""
    error = pickle.loads(pickle.dumps(saqa.SaqaError("qa.jsonl line 3: expected an object")))
    assert type(error) is saqa.SaqaError and str(error) == "qa.jsonl line 3: expected an object"
    assert saqa.SaqaError.__module__ == "saqa" and saqa.SaqaError is saqa._saqa.SaqaError


def test_even_ranks_have_equal_lengths(db):
    a = make(db, rank=0, world_size=3, even=True)
    b = make(db, rank=2, world_size=3, even=True)
    assert len(a) == len(b) == a.dataset.total_slots // 3


def test_an_even_ranks_indices_count_its_own_items(db):
    """With `even` a rank has fewer items than its own part (13 of 14 here):
    ds[-1] is its last item and ds[len(ds)] is out of range, as for a list."""
    ds = make(db, rank=0, world_size=3, even=True)
    assert len(ds) == 13 and len(ds.dataset) == 14
    assert ds[-1]["id"] == ds[12]["id"] and [it["id"] for it in ds.__getitems__([-1, 0])] == [ds[12]["id"], ds[0]["id"]]
    for index in (13, -14):
        with pytest.raises(IndexError, match=f"index {index} out of range for 13 items"):
            ds[index]
        with pytest.raises(IndexError, match=f"index {index} out of range for 13 items"):
            ds.__getitems__([0, index])


SCRIPT = """
import json, sys
import torch.distributed as dist
import saqa, saqa.torch
dist.init_process_group("gloo")
ds = saqa.torch.TorchDataset(saqa.Source(), "train", seed=0, image_size=(64, 36), load_points=False)
ids = [ds[i]["id"] for i in range(len(ds))]
with open(f"{sys.argv[1]}/rank{dist.get_rank()}.json", "w") as f:
    json.dump({"rank": ds.rank, "world": ds.world_size, "even": ds.even, "len": len(ds), "ids": ids}, f)
dist.barrier()
dist.destroy_process_group()
"""


@pytest.mark.slow
def test_torchrun_ranks_are_disjoint_and_together_the_epoch(db, tmp_path):
    script = tmp_path / "ranks.py"
    script.write_text(SCRIPT)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(script), str(tmp_path)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [r["rank"] for r in ranks] == [0, 1] and all(r["world"] == 2 for r in ranks)
    # Under DDP the ranks' lengths are equal without being asked (unequal ones hang DDP).
    assert all(r["even"] for r in ranks) and ranks[0]["len"] == ranks[1]["len"]
    a, b = set(ranks[0]["ids"]), set(ranks[1]["ids"])
    assert a.isdisjoint(b)
    one = saqa.SaqaDataset(db, "train", seed=0, image_size=(64, 36), load_points=False)
    makeable = {one[i]["id"] for i in range(len(one)) if one.skip_reason(i) is None}
    assert a | b == makeable
    assert len(ranks[0]["ids"]) + len(ranks[1]["ids"]) == one.total_slots


SPAWN_BREAK = """
import torch
from torch.utils.data import DataLoader
import saqa, saqa.torch

if __name__ == "__main__":
    ds = saqa.torch.TorchDataset(saqa.Source(), "train", seed=2, batch_size=4)
    dl = DataLoader(ds, batch_size=4, num_workers=2, multiprocessing_context="spawn",
                    collate_fn=saqa.torch.collate)
    for epoch in range(2):
        for i, batch in enumerate(dl):
            if i == 3:
                break  # full-size batches still being made and sent
    print("done")
"""


@pytest.mark.slow
def test_spawned_workers_shut_down_cleanly_after_a_break(tmp_path):
    """A spawned worker ends with the interpreter's shutdown; it waits for its
    queue's feeder thread first, which would otherwise still be inside torch
    sending the last batch ("terminate called without an active exception",
    the worker killed by SIGABRT)."""
    script = tmp_path / "spawn_break.py"
    script.write_text(SPAWN_BREAK)
    for run in range(3):
        p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
        out = p.stdout + p.stderr
        assert p.returncode == 0 and "done" in p.stdout, out
        assert "terminate called" not in out and "Aborted" not in out, f"run {run}: {out}"
