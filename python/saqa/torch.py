"""PyTorch: a `torch.utils.data.Dataset` over the saqa loader, and `collate`.

    ds = saqa.torch.SaqaDataset(saqa.NuScenes(), split="train", seed=0)
    dl = DataLoader(ds, batch_size=8, num_workers=2, persistent_workers=True,
                    collate_fn=saqa.torch.collate)       # shuffle=False: saqa shuffles
    for epoch in range(n):
        ds.set_epoch(epoch)                               # reaches persistent workers
        for batch in dl: ...

Under `torchrun` the rank and world size come from `torch.distributed`
(or pass them): rank r serves a disjoint part of every epoch, and the ranks
together serve the whole epoch. Each epoch's order is shuffled by saqa from
(seed, epoch), so use a sequential sampler (the default with shuffle=False).
`even=True` gives every rank the same length (floor of slots / world size),
which DDP needs to keep its ranks in step; it leaves out at most
world_size - 1 slots of an epoch (different ones each epoch).
"""

from __future__ import annotations

from typing import Sequence

import math

import numpy as np
import torch
import torch.utils.data

from . import Dataset, NuScenes


class SaqaDataset(torch.utils.data.Dataset):
    """Map-style dataset: item i of the current epoch (see `saqa.Dataset`).

    The epoch lives in a shared-memory tensor, so `set_epoch` in the main
    process reaches DataLoader workers, persistent ones included, whatever
    the start method (fork, spawn, forkserver).
    """

    def __init__(
        self,
        db: NuScenes | None = None,
        split: str = "train",
        seed: int = 0,
        tasks: Sequence[str] | None = None,
        per_sample: int = 1,
        image_size: tuple[int, int] | None = None,
        rank: int | None = None,
        world_size: int | None = None,
        load_points: bool = True,
        even: bool = False,
    ):
        if rank is None or world_size is None:
            dist = torch.distributed
            if dist.is_available() and dist.is_initialized():
                rank = dist.get_rank() if rank is None else rank
                world_size = dist.get_world_size() if world_size is None else world_size
            else:
                rank = 0 if rank is None else rank
                world_size = 1 if world_size is None else world_size
        self.rank, self.world_size, self.even = int(rank), int(world_size), bool(even)
        self.dataset = Dataset(
            NuScenes() if db is None else db,
            split=split,
            seed=seed,
            tasks=tasks,
            per_sample=per_sample,
            image_size=image_size,
            rank=self.rank,
            world_size=self.world_size,
            load_points=load_points,
        )
        self._epoch = torch.zeros(1, dtype=torch.int64).share_memory_()

    def set_epoch(self, epoch: int) -> None:
        self._epoch[0] = int(epoch)

    @property
    def epoch(self) -> int:
        return int(self._epoch[0])

    def __len__(self) -> int:
        if self.even:
            return self.dataset.total_slots // self.world_size
        return len(self.dataset)

    def __getitem__(self, index: int) -> dict:
        return self.dataset.get(self.epoch, index)

    def __getitems__(self, indices) -> list[dict]:
        # In a DataLoader worker the batch is decoded straight into shared
        # memory, so sending it to the main process copies nothing (torch
        # would otherwise copy every batch into a fresh shared segment).
        in_worker = torch.utils.data.get_worker_info() is not None
        return self.dataset.get_many(self.epoch, indices, alloc=_shared_array if in_worker else None)


def _shared_array(shape):
    """A writable numpy view of a new shared-memory uint8 tensor of `shape`."""
    storage = torch.UntypedStorage._new_shared(math.prod(shape))
    return torch.empty(0, dtype=torch.uint8).set_(storage).view(shape).numpy()


def _batch_array(items: list[dict]):
    """The (B, cameras, H, W, 3) array (or shared-memory tensor) that a native
    batch's images are consecutive views of (`__getitems__` makes them so),
    or None."""
    if not items or not items[0]["images"]:
        return None
    first = items[0]["images"][0]
    owner = first.base
    if owner is None:
        return None
    if owner.ndim == 5 and isinstance(owner.base, torch.Tensor) and owner.base.is_shared():
        # Decoded into _shared_array's tensor: hand the tensor itself on.
        shape = (len(items), len(items[0]["images"])) + first.shape
        for i, it in enumerate(items):
            for c, img in enumerate(it["images"]):
                if img.base is not owner:
                    return None
        if owner.shape == shape and owner.base.data_ptr() == owner.__array_interface__["data"][0]:
            return owner.base
        return None
    if owner.ndim != 1:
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
    return owner.reshape((len(items), n) + first.shape)


_LISTS = ("id", "task", "sample_token", "question", "answer", "target", "cameras", "prompts", "objects", "epoch", "index")


def collate(items: list[dict]) -> dict:
    """A batch: `images` (B, 6, H, W, 3) uint8 when all images share a size
    (else a list per item), `intrinsics` (B, 6, 3, 3) and `camera_from_ego`
    (B, 6, 4, 4) float64, `points` a list of (N_i, 4) float32 tensors (counts
    differ) with `num_points` (B,), and the other fields as lists."""
    batch: dict = {k: [it[k] for it in items] for k in _LISTS}
    stacked = _batch_array(items)
    if isinstance(stacked, torch.Tensor):
        batch["images"] = stacked
    elif stacked is not None:
        batch["images"] = torch.from_numpy(stacked)
    elif len({img.shape for it in items for img in it["images"]}) == 1 and all(
        len(it["images"]) == len(items[0]["images"]) for it in items
    ):
        # One allocation and one copy (stacking per item first would copy twice).
        flat = np.stack([img for it in items for img in it["images"]])
        batch["images"] = torch.from_numpy(flat.reshape((len(items), -1) + flat.shape[1:]))
    else:
        batch["images"] = [[torch.from_numpy(img) for img in it["images"]] for it in items]
    batch["intrinsics"] = torch.from_numpy(np.stack([it["intrinsics"] for it in items]))
    batch["camera_from_ego"] = torch.from_numpy(np.stack([it["camera_from_ego"] for it in items]))
    if all(it["points"] is not None for it in items):
        batch["points"] = [torch.from_numpy(it["points"]) for it in items]
        batch["num_points"] = torch.tensor([len(it["points"]) for it in items], dtype=torch.int64)
    else:
        batch["points"] = None
        batch["num_points"] = None
    return batch
