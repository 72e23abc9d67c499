"""PyTorch: a `torch.utils.data.IterableDataset` over the saqa loader, and `collate`.

    ds = saqa.torch.TorchDataset(saqa.Source(), split="train", seed=0, batch_size=8)
    dl = DataLoader(ds, batch_size=8, num_workers=2, persistent_workers=True,
                    collate_fn=saqa.torch.collate)       # the same batch_size
    for epoch in range(n):
        ds.set_epoch(epoch)                               # reaches persistent workers
        for batch in dl: ...

Under `torchrun` the rank and world size come from `torch.distributed`
(or pass them): rank r serves a disjoint part of every epoch, and the ranks
together serve the whole epoch. Each epoch's order is shuffled by saqa from
(seed, epoch). The dataset is iterable, so torch's DataLoader itself refuses
a sampler (a `DistributedSampler` would divide the epoch a second time),
`shuffle=True` and a batch_sampler; `ds[i]`, `len(ds)` and
`ds.__getitems__(indices)` index this rank's epoch.
With DataLoader workers, give the DataLoader's batch size to the dataset
too: worker w of n serves batches w, w + n, ..., which the DataLoader
hands out in turn, so the batches are the epoch's in order whatever
num_workers is.
With an initialised process group every rank gets the same length (floor of
slots / world size), which DDP needs to keep its ranks in step (unequal
lengths hang the job at the last batch); it leaves out at most
world_size - 1 slots of an epoch, different ones each epoch. `even=False`
asks for the ranks' own lengths instead (they differ by at most one).

In a DataLoader worker each batch is decoded straight into a shared-memory
segment that the worker reuses once the main process has freed every tensor
on it (see `_Segments`): keep a batch as long as you like, but hand its
images on to a third process as a copy (`.clone()`).

The fusion model in PyTorch, the twin of saqa's candle model parameter for
parameter: `GradualFusionQFormer` (with `QFormerConfig.paper()` / `.demo()`
and the gate "per_head", "single" or "open"), `GroundingNet` (the model
`saqa train` trains), `BevEncoder` (its LiDAR encoder), `MemoryBank`, and `load_safetensors` /
`save_safetensors` for the files candle writes and reads.
"""

from __future__ import annotations

from typing import Iterator, Sequence

import gc
import math
import multiprocessing.queues
import multiprocessing.util
import os
import threading
import time
import warnings
import weakref

import numpy as np
import torch
import torch.utils.data
from multiprocessing.reduction import ForkingPickler
from torch.multiprocessing import reductions

from . import SaqaDataset as _Native, SaqaError, Source, _flag, _index, _whole, _whole_or_none
from ._fusion import (  # noqa: F401  (the fusion model, exported here)
    BevEncoder,
    GradualFusionQFormer,
    GroundingNet,
    MemoryBank,
    QFormerConfig,
    frustum_points,
    load_safetensors,
    normalise,
    save_safetensors,
)


class TorchDataset(torch.utils.data.IterableDataset):
    """This rank's part of every epoch, in saqa's order (see `saqa.SaqaDataset`).

    Iterating gives the items of the current epoch in order; in DataLoader
    workers each worker serves whole batches of `batch_size` in turn (so it
    must be the DataLoader's batch size, and is needed there). `ds[i]`,
    `len(ds)` and `ds.__getitems__(indices)` index the same items, for a
    map-style wrapper of one's own (`torch.utils.data.Subset`).

    The epoch lives in a shared-memory tensor, so `set_epoch` in the main
    process reaches DataLoader workers, persistent ones included, whatever
    the start method (fork, spawn, forkserver).
    """

    def __init__(
        self,
        db: Source | None = None,
        split: str | None = None,
        seed: int | None = None,
        tasks: Sequence[str] | None = None,
        per_sample: int | None = None,
        image_size: tuple[int, int] | None = None,
        rank: int | None = None,
        world_size: int | None = None,
        load_points: bool = True,
        even: bool | None = None,
        blind: bool = False,
        sp01_yes: float | None = None,
        per_task: dict[str, int] | None = None,
        balance_targets: str | None = None,
        sp01_drivable: str | None = None,
        batch_size: int | None = None,
    ):
        dist = torch.distributed
        distributed = dist.is_available() and dist.is_initialized()
        if rank is None or world_size is None:
            if distributed:
                rank = dist.get_rank() if rank is None else rank
                world_size = dist.get_world_size() if world_size is None else world_size
            else:
                rank = 0 if rank is None else rank
                world_size = 1 if world_size is None else world_size
        if even is None:
            even = distributed  # DDP needs equal lengths on every rank
        self.rank, self.world_size, self.even = _whole("rank", rank), _whole("world_size", world_size), _flag("even", even)
        self.batch_size = batch_size
        self.dataset = _Native(
            Source() if db is None else db,
            split=split,
            seed=seed,
            tasks=tasks,
            per_sample=per_sample,
            image_size=image_size,
            rank=self.rank,
            world_size=self.world_size,
            load_points=load_points,
            blind=blind,
            sp01_yes=sp01_yes,
            per_task=per_task,
            balance_targets=balance_targets,
            sp01_drivable=sp01_drivable,
        )
        self._epoch = torch.zeros(1, dtype=torch.int64).share_memory_()
        self._served_last = False  # in a worker: this pass has served the epoch's last batch

    def __setstate__(self, state) -> None:
        self.__dict__.update(state)
        # A copy (copy.deepcopy, pickle, torch.load) has an epoch of its own,
        # which must be shared again to reach the workers forked from it.
        # A spawned worker's copy arrives shared with the main process's.
        if not self._epoch.is_shared():
            self._epoch.share_memory_()

    @property
    def batch_size(self) -> int | None:
        return self._batch_size

    @batch_size.setter
    def batch_size(self, value: int | None) -> None:
        size = _whole_or_none("batch_size", value)
        if size == 0:
            raise SaqaError("batch_size 0: expected a whole number >= 1 (the DataLoader's batch size)")
        self._batch_size = size

    def set_epoch(self, epoch: int) -> None:
        # Any epoch the loader takes (0 .. 2**64 - 1), kept as the int64 of its bits.
        epoch = _whole("epoch", epoch)
        self._epoch[0] = epoch - 2**64 if epoch >= 2**63 else epoch

    @property
    def epoch(self) -> int:
        return int(self._epoch[0]) % 2**64

    def __len__(self) -> int:
        if self.even:
            return self.dataset.total_slots // self.world_size
        return len(self.dataset)

    def __iter__(self) -> Iterator[dict]:
        epoch, n = self.epoch, len(self)
        worker = torch.utils.data.get_worker_info()
        if worker is None:
            first, step = 0, 1
        elif self.batch_size is None:
            raise SaqaError(
                "saqa.torch.TorchDataset in DataLoader workers needs batch_size=, the DataLoader's "
                "batch size: each worker serves whole batches in turn, so that the batches are the "
                "epoch's in order whatever num_workers is"
            )
        else:
            first, step = worker.id, worker.num_workers
        size = self.batch_size or 1  # the main process decodes one item at a time without it
        batches = -(-n // size)
        self._served_last = False
        for batch in range(first, batches, step):
            items = self._batch(epoch, range(batch * size, min(n, (batch + 1) * size)))
            self._served_last = batch == batches - 1
            items.reverse()
            while items:  # hold no item once it is handed on (its segment is free when the batch is)
                yield items.pop()

    # Indices count this dataset's items: with `even`, fewer than the rank's own.
    def __getitem__(self, index: int) -> dict:
        return self.dataset.get(self.epoch, _index(index, len(self)))

    def __getitems__(self, indices) -> list[dict]:
        n = len(self)
        return self._batch(self.epoch, [_index(i, n) for i in indices])

    def _batch(self, epoch: int, indices) -> list[dict]:
        # In a DataLoader worker the batch is decoded straight into a
        # recycled shared segment, so sending it to the main process copies
        # nothing (torch would otherwise copy every batch into a fresh one).
        in_worker = torch.utils.data.get_worker_info() is not None
        return self.dataset.get_many(epoch, indices, alloc=_segments().acquire if in_worker else None)


def _shared_storage(nbytes: int):
    """A fresh shared-memory storage of `nbytes` (public API only)."""
    return torch.UntypedStorage(nbytes).share_memory_()


# The oldest torch on which recycling's accounting is verified (the tests of
# python/tests/test_torch.py, by scripts/test-torch-versions); elsewhere every
# batch goes into a fresh segment, as torch's own workers do.
RECYCLE_FROM = (2, 16)


def _torch_version() -> tuple[int, int]:
    major, minor = torch.__version__.split("+")[0].split(".")[:2]
    return int(major), int(minor)


def recycling_supported() -> bool:
    """Whether DataLoader workers recycle their shared-memory segments on this torch."""
    return _torch_version() >= RECYCLE_FROM and _storages_outlive_their_names()


def _storages_outlive_their_names() -> bool:
    """Whether a storage's Python object lives exactly as long as the storage
    (while any tensor uses it, and no longer), which a weak reference to it
    then observes: the behaviour the worker-side check stands on."""
    try:
        alias = torch.from_numpy(np.zeros(8, dtype=np.uint8))
        lease = weakref.ref(alias.untyped_storage())
        view = alias[2:]
        del alias
        gc.collect()
        held = lease() is not None  # the view still uses it
        del view
        gc.collect()
        return held and lease() is None
    except Exception:
        return False


class SaqaDataset(TorchDataset):
    """Deprecated: `saqa.torch.TorchDataset`, under the name it shared with
    `saqa.SaqaDataset`. Kept for one release; making one warns."""

    def __init__(self, *args, **kwargs):
        warnings.warn(
            "saqa.torch.SaqaDataset is now saqa.torch.TorchDataset (same arguments); the old name goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        super().__init__(*args, **kwargs)


class _Segments:
    """A DataLoader worker's shared-memory batch buffers, recycled.

    A fresh shared segment costs the kernel more than decoding into it (its
    pages are allocated, zeroed and mapped one by one: at full size a 415 MB
    batch), so a worker decodes into one of at most `CAPACITY` segments that
    it keeps. A segment is reused only when nothing on it is alive anywhere:

    - in this worker: the pool keeps each segment's storage to itself and
      hands out an alias of it, a storage of its own on the same memory
      (`torch.from_numpy`); every tensor, view, numpy array or storage object
      made from a batch uses the alias, whose Python object lives exactly as
      long as it is used, so a weak reference to it (the lease) dies when the
      last user in this worker is gone;
    - in the receiving process: every time the alias leaves the worker
      through torch's multiprocessing pickler (whatever carries it: a tensor,
      a view, a tensor subclass, a storage, in any structure a collate_fn
      builds) `_reduce_storage` sends the segment's own storage instead and
      counts it in `counts[0, k]`, and the receiver's `_rebuild_sent`
      counts it in `counts[1, k]` once the storage it rebuilt is freed (with
      every tensor, view, numpy array or pinned source on it). The segment is
      free when the two are equal. Each row has one writer (the worker, the
      receiver), so no count is lost. Pickling counts before the batch can be
      dropped, so a batch on its way is never free.

    When no segment is free (the main process holds many batches) the batch
    goes into a fresh segment that is not kept, as torch's own workers do.
    Only public torch APIs are used; the behaviour the lease stands on is
    probed once, and recycling is on only from torch `RECYCLE_FROM` (see
    `recycling_supported`); elsewhere every batch goes into a fresh segment,
    correct but slower.

    Under the `file_system` sharing strategy every storage sent keeps its
    /dev/shm file until the receiver has rebuilt it, and a batch still on
    its way when the main process stops reading (a `break`) is never
    rebuilt: torch keeps such files until the main process exits. So there
    each send of a storage saqa made for a batch (the segments, and the one
    storage `collate` packs a batch's small tensors into) is marked, the
    receiver marks it received, and at exit the worker gives back the sends
    that were never received (`_close_segments`), with torch's own
    `_shared_decref`, the call by which a receiver gives one back."""

    CAPACITY = 4
    # Sends awaiting their receipt (file_system strategy); beyond these (a
    # collate_fn that sends thousands of saqa's storages at once) a send is
    # not marked, so its file stays as torch keeps it.
    MARKS = 4096
    # Where the counters' own receipts sit in `shared` (after sends and releases).
    OWN = 2 * CAPACITY

    def __init__(self):
        self.pid = os.getpid()
        self.lock = threading.RLock()  # a dataset wrapper may make batches in threads
        self.recycle = recycling_supported()
        self.file_system = (
            torch.multiprocessing.get_sharing_strategy() == "file_system"
            and hasattr(torch.UntypedStorage, "_shared_decref")
        )
        # The counters the receiver writes, on one shared storage: sends and
        # releases per segment, this storage's own receipts, the marks.
        k = self.CAPACITY
        self.shared = torch.zeros(2 * k + 1 + self.MARKS, dtype=torch.int64).share_memory_()
        self.counts = self.shared[: 2 * k].view(2, k)
        self.own_received = self.shared[self.OWN :][:1]
        self.marks = self.shared[self.OWN + 1 :]
        self.own_sent = 0
        self.unreceived: dict[int, torch.UntypedStorage] = {}  # mark -> the storage whose send it marks
        self.made: dict[int, weakref.ref] = {}  # id -> the storages made for batches
        self.closed = False
        self.storages: list = [None] * self.CAPACITY
        self.leases: list = [None] * self.CAPACITY
        if self.recycle or self.file_system:
            ForkingPickler.register(torch.UntypedStorage, _reduce_storage)
        # A worker leaves through os._exit, which frees nothing: under the
        # file_system sharing strategy its segments would outlive it (until
        # the main process exits). Run after the queues have been flushed.
        multiprocessing.util.Finalize(None, _close_segments, exitpriority=-10)
        # A spawned worker ends with the interpreter's own shutdown, which
        # tears torch down while the queue's feeder thread may still be
        # pickling the last batch inside it (DataLoader cancels joining it
        # after a `break`): "terminate called without an active exception".
        # Wait for the feeder first, after the queue is closed (priority 10);
        # what it sends and nobody receives is given back by _close_segments.
        multiprocessing.util.Finalize(None, _join_feeders, exitpriority=5)

    def _free(self, k: int) -> bool:
        lease = self.leases[k]
        if lease is not None and lease() is not None:
            return False
        return int(self.counts[0, k]) == int(self.counts[1, k])

    def acquire(self, shape):
        """A writable numpy view, of `shape` (uint8), of a free segment."""
        size = math.prod(shape)
        with self.lock:  # until the lease exists, which makes the segment taken
            free = [k for k in range(self.CAPACITY) if self.recycle and self._free(k)]
            fits = [k for k in free if self.storages[k] is not None and self.storages[k].nbytes() == size]
            empty = [k for k in free if self.storages[k] is None]
            if not free:
                return torch.empty(0, dtype=torch.uint8).set_(self.make(size)).view(shape).numpy()
            # A segment of this size, else an unused slot, else one of
            # another size (an epoch's smaller last batch) is remade.
            k = (fits or empty or free)[0]
            if not fits:
                self.storages[k] = None  # unmapped before the new one is made
                self.storages[k] = _shared_storage(size)
            segment = torch.empty(0, dtype=torch.uint8).set_(self.storages[k]).view(shape)
            alias = torch.from_numpy(segment.numpy())
            self.leases[k] = weakref.ref(alias.untyped_storage())
            return alias.numpy()

    def make(self, nbytes: int):
        """A fresh shared storage for one batch, whose sends are marked."""
        storage = _shared_storage(nbytes)
        if self.file_system:
            with self.lock:
                self.made = {i: r for i, r in self.made.items() if r() is not None}
                self.made[id(storage)] = weakref.ref(storage)
        return storage

    def _made(self, storage) -> bool:
        ref = self.made.get(id(storage))
        return ref is not None and ref() is storage

    def _is_own(self, storage) -> bool:
        own = self.shared.untyped_storage()
        return storage.data_ptr() == own.data_ptr() and storage.nbytes() == own.nbytes()

    def _mark(self, storage) -> int:
        """A mark for one send of `storage`, held until it is received (-1: none free)."""
        marks = self.marks.numpy()
        for m in [m for m in self.unreceived if marks[m] != 0]:
            del self.unreceived[m]
        for m in range(self.MARKS):
            if m not in self.unreceived:
                marks[m] = 0
                self.unreceived[m] = storage
                return m
        return -1

    def reduce(self, storage):
        """`_reduce_storage` for this worker (under `_RELEASE_LOCK`)."""
        if self.closed:
            return reductions.reduce_storage(storage)
        if self.file_system and self._is_own(storage):
            self.own_sent += 1
            return _rebuild_own, reductions.reduce_storage(storage)  # (rebuild, args)
        slot = self.slot_of(storage)
        sent = storage if slot is None else self.storages[slot]
        marked = self.file_system and (slot is not None or self._made(storage))
        rebuild, args = reductions.reduce_storage(sent)
        if slot is None and not marked:
            return rebuild, args
        mark = self._mark(sent) if marked else -1
        if slot is not None:
            self.counts[0, slot] += 1
        return _rebuild_sent, (rebuild, args, self.counts, -1 if slot is None else slot, self.marks, mark)

    def close(self) -> None:
        """Give back the sends never received (file_system strategy) and
        drop the segments (`_RELEASE_LOCK` held)."""
        self.closed = True
        if self.file_system:
            marks = self.marks.numpy()
            for m, storage in self.unreceived.items():
                if marks[m] == 0:
                    storage._shared_decref()
            own = self.shared.untyped_storage()
            for _ in range(self.own_sent - int(self.own_received[0])):
                own._shared_decref()
        self.unreceived.clear()
        self.made.clear()
        self.storages = [None] * self.CAPACITY
        self.leases = [None] * self.CAPACITY

    def slot_of(self, storage) -> int | None:
        """The kept segment whose current alias `storage` is (or a storage
        made on all of it while the alias lives), or None."""
        ptr, size = storage.data_ptr(), storage.nbytes()
        for k, kept in enumerate(self.storages):
            lease = self.leases[k]
            alias = lease() if lease is not None else None
            if alias is not None and kept.data_ptr() == ptr and kept.nbytes() == size:
                return k
        return None


_SEGMENTS: _Segments | None = None
# Reentrant: a release can run inside another, when the allocation in one
# starts the garbage collector and that frees another leased storage.
_RELEASE_LOCK = threading.RLock()


def _segments() -> _Segments:
    """This process's `_Segments`, made in a DataLoader worker (never pickled;
    a process forked from a worker makes its own)."""
    global _SEGMENTS
    if _SEGMENTS is None or _SEGMENTS.pid != os.getpid():
        _SEGMENTS = _Segments()
    return _SEGMENTS


# How long a worker waits at exit for its queue to hand on the last batches:
# less than the DataLoader waits for a worker to exit (5 s).
FEEDER_WAIT_S = 3.0


def _join_feeders() -> None:
    """Wait (boundedly) for this process's multiprocessing queue feeder
    threads, which hold the batches still being sent."""
    deadline = time.monotonic() + FEEDER_WAIT_S
    for t in threading.enumerate():
        if t.name == "QueueFeederThread" and t is not threading.current_thread():
            t.join(max(0.0, deadline - time.monotonic()))


def _drop_abandoned_batches() -> None:
    """Drop what this process's multiprocessing queues still hold unsent
    after their joining was cancelled (a DataLoader worker's result queue
    after a `break`): nothing will send it, and os._exit would keep its
    storages mapped, which under the file_system strategy keeps their files."""
    # type(), not isinstance: some objects' __class__ warns (deprecated aliases).
    for queue in [q for q in gc.get_objects() if issubclass(type(q), multiprocessing.queues.Queue)]:
        buffer, notempty = getattr(queue, "_buffer", None), getattr(queue, "_notempty", None)
        if getattr(queue, "_joincancelled", False) and buffer is not None and notempty is not None:
            with notempty:
                stop = [obj for obj in buffer if obj is getattr(multiprocessing.queues, "_sentinel", None)]
                buffer.clear()
                buffer.extend(stop)  # the feeder thread's stop sentinel


def _close_segments() -> None:
    global _SEGMENTS
    if _SEGMENTS is not None and _SEGMENTS.pid == os.getpid():
        if _SEGMENTS.file_system:
            _drop_abandoned_batches()
        with _RELEASE_LOCK:
            _SEGMENTS.close()
        _SEGMENTS = None
        gc.collect()  # the storages are unmapped (and their files go) now, not at os._exit


def _reduce_storage(storage):
    """torch's pickling of a storage for another process, which for the alias
    of a kept segment sends the segment itself and counts it as sent, and
    marks the sends of saqa's storages under the file_system strategy."""
    segments = _SEGMENTS
    if segments is None or segments.pid != os.getpid():
        return reductions.reduce_storage(storage)
    with _RELEASE_LOCK:
        return segments.reduce(storage)


def _rebuild_sent(rebuild, args, counts, slot: int, marks, mark: int):
    """The receiver's side of `_reduce_storage`: the storage, its send marked
    received, and for a segment counted as released by the finalizer once
    it is freed."""
    storage = rebuild(*args)
    if mark >= 0:
        marks[mark] = 1
    if slot >= 0:
        weakref.finalize(storage, _release, counts, slot, os.getpid()).atexit = False
    return storage


def _rebuild_own(rebuild, args):
    """The receiver's side of a send of a worker's counters: counted received."""
    storage = rebuild(*args)
    with _RELEASE_LOCK:
        own = torch.empty(0, dtype=torch.uint8).set_(storage).view(torch.int64)
        own[_Segments.OWN] += 1
    return storage


def _release(counts, slot: int, pid: int) -> None:
    # A process forked from the receiver inherits this finalizer with a
    # copy of the storage; its copy going away releases nothing.
    if os.getpid() != pid:
        return
    with _RELEASE_LOCK:  # finalizers run in whichever thread frees the storage
        counts[1, slot] += 1


def _batch_array(items: list[dict]):
    """The (B, cameras, H, W, 3) array that a native batch's images are, in
    order, consecutive views of (`__getitems__` makes them so), or None
    (e.g. after a collate_fn reordered or flipped them). In a worker it is the
    shared-memory tensor they were decoded into, handed on as is."""
    if not items or not items[0]["images"]:
        return None
    first = items[0]["images"][0]
    owner = first.base
    if owner is None or not owner.flags["C_CONTIGUOUS"]:
        return None
    n, frame = len(items[0]["images"]), first.nbytes
    start = owner.__array_interface__["data"][0]
    if owner.nbytes != len(items) * n * frame:
        return None
    for i, it in enumerate(items):
        if len(it["images"]) != n:
            return None
        for c, img in enumerate(it["images"]):
            if img.base is not owner or img.shape != first.shape or not img.flags["C_CONTIGUOUS"]:
                return None
            if img.__array_interface__["data"][0] != start + (i * n + c) * frame:
                return None
    shape = (len(items), n) + first.shape
    tensor = owner.base
    if isinstance(tensor, torch.Tensor) and tensor.data_ptr() == start and tuple(tensor.shape) == shape:
        return tensor
    return owner.reshape(shape)


_LISTS = ("id", "task", "sample_token", "question", "answer", "target", "cameras", "prompts", "objects", "epoch", "index")


class _Tensors:
    """Tensors made from numpy arrays: in the main process the arrays
    themselves (`torch.from_numpy`); in a DataLoader worker copies on one
    shared storage per batch (one /dev/shm file or descriptor to send, not
    one per tensor, and under the file_system strategy one whose sends the
    worker marks, see `_Segments`)."""

    ALIGN = 64

    def __init__(self):
        self.in_worker = torch.utils.data.get_worker_info() is not None
        self.arrays: list[np.ndarray] = []

    def add(self, array: np.ndarray) -> int:
        self.arrays.append(np.ascontiguousarray(array))
        return len(self.arrays) - 1

    def made(self) -> list[torch.Tensor]:
        if not self.in_worker:
            return [torch.from_numpy(a) for a in self.arrays]
        offsets, end = [], 0
        for a in self.arrays:
            offsets.append(end)
            end += -(-a.nbytes // self.ALIGN) * self.ALIGN
        storage = _segments().make(max(end, 1))
        out = []
        for a, offset in zip(self.arrays, offsets):
            t = torch.empty(0, dtype=torch.uint8).set_(storage, offset, (a.nbytes,), (1,))
            t = t.view(torch.from_numpy(a[:0].reshape(-1)).dtype).view(a.shape)
            t.numpy()[...] = a
            out.append(t)
        return out


def _check_batch_size(n: int) -> None:
    """Warn, in a DataLoader worker over a TorchDataset, when a batch is not
    the dataset's batch_size (the epoch's short last batch aside): the
    worker's batches then mix the dataset's, and their order depends on
    num_workers."""
    worker = torch.utils.data.get_worker_info()
    ds = worker.dataset if worker is not None else None
    if not isinstance(ds, TorchDataset) or ds.batch_size is None or n == ds.batch_size:
        return
    if n < ds.batch_size and ds._served_last:
        return
    warnings.warn(
        f"saqa.torch.collate: a batch of {n} items from a TorchDataset(batch_size={ds.batch_size}): give "
        "the dataset the DataLoader's batch size, or the batches are not the epoch's in order "
        "(every item still comes once an epoch)",
        stacklevel=2,
    )


def collate(items: list[dict]) -> dict:
    """A batch: `images` (B, 6, H, W, 3) uint8 when all images share a size
    (else a list per item), `intrinsics` (B, 6, 3, 3) and `camera_from_ego`
    (B, 6, 4, 4) float64, `points` a list of (N_i, 4) float32 tensors (counts
    differ) with `num_points` (B,), and the other fields as lists."""
    if not items:
        raise SaqaError("collate: no items (a batch holds at least one)")
    _check_batch_size(len(items))
    batch: dict = {k: [it[k] for it in items] for k in _LISTS}
    tensors = _Tensors()
    stacked = _batch_array(items)
    images = None
    if isinstance(stacked, torch.Tensor):
        batch["images"] = stacked
    elif stacked is not None:
        batch["images"] = torch.from_numpy(stacked)
    elif len({img.shape for it in items for img in it["images"]}) == 1 and all(
        len(it["images"]) == len(items[0]["images"]) for it in items
    ):
        # One allocation and one copy (stacking per item first would copy twice).
        flat = np.stack([img for it in items for img in it["images"]])
        images = tensors.add(flat.reshape((len(items), -1) + flat.shape[1:]))
    else:
        batch["images"] = [[torch.from_numpy(img) for img in it["images"]] for it in items]
    intrinsics = tensors.add(np.stack([it["intrinsics"] for it in items]))
    camera_from_ego = tensors.add(np.stack([it["camera_from_ego"] for it in items]))
    points = None
    if all(it["points"] is not None for it in items):
        points = [tensors.add(it["points"]) for it in items]
        num_points = tensors.add(np.array([len(it["points"]) for it in items], dtype=np.int64))
    made = tensors.made()
    if images is not None:
        batch["images"] = made[images]
    batch["intrinsics"] = made[intrinsics]
    batch["camera_from_ego"] = made[camera_from_ego]
    if points is not None:
        batch["points"] = [made[i] for i in points]
        batch["num_points"] = made[num_points]
    else:
        batch["points"] = None
        batch["num_points"] = None
    return batch
