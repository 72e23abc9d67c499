"""DataLoader: the same batches with 0 or 2 workers (fork and spawn),
set_epoch reaching persistent workers, and torchrun ranks that split an
epoch disjointly and together cover it."""

import json
import os
import pathlib
import subprocess
import sys

import pytest
import torch
from torch.utils.data import DataLoader

import saqa
import saqa.torch

SIZE = (96, 54)
FIRST = list(range(24))


def make(db, **kw):
    return saqa.torch.SaqaDataset(db, "train", seed=2, image_size=SIZE, **kw)


def run_epochs(db, workers, context):
    ds = make(db)
    dl = DataLoader(
        ds,
        batch_size=4,
        sampler=FIRST,
        num_workers=workers,
        multiprocessing_context=context,
        persistent_workers=workers > 0,
        collate_fn=saqa.torch.collate,
    )
    out = []
    for epoch in (0, 1):
        ds.set_epoch(epoch)
        ids, images, points = [], [], []
        for batch in dl:
            ids += batch["id"]
            images.append(batch["images"])
            points += batch["points"]
        out.append((ids, torch.cat(images), points))
    return out


@pytest.mark.parametrize("workers,context", [(2, "fork"), (2, "spawn")])
def test_workers_give_the_same_batches_as_the_main_process(db, workers, context):
    base = run_epochs(db, 0, None)
    got = run_epochs(db, workers, context)
    for (ids0, img0, pts0), (ids1, img1, pts1) in zip(base, got):
        assert ids0 == ids1
        assert torch.equal(img0, img1)
        assert all(torch.equal(a, b) for a, b in zip(pts0, pts1))
    # Persistent workers saw set_epoch: epoch 1 is epoch 1's items, not epoch 0's again.
    assert got[0][0] != got[1][0]
    ds = saqa.Dataset(db, "train", seed=2, image_size=SIZE)
    assert got[1][0] == [ds.get(1, i)["id"] for i in FIRST]


def _decoded_into_shared_memory(items):
    return isinstance(saqa.torch._batch_array(items), torch.Tensor)


def test_workers_decode_batches_straight_into_shared_memory(db):
    """In a worker the batch tensor is the shared-memory one the images were
    decoded into (nothing is copied to send it); in the main process it is
    the recycled native buffer."""
    flags = {}
    for workers in (0, 1):
        dl = DataLoader(make(db), batch_size=4, sampler=FIRST[:8], num_workers=workers,
                        collate_fn=_decoded_into_shared_memory)
        flags[workers] = list(dl)
    assert flags == {0: [False, False], 1: [True, True]}


def _segment(tensor):
    """The shared-memory file (its inode) a tensor received from a worker maps."""
    fd, _ = tensor.untyped_storage()._share_fd_cpu_()
    return os.fstat(fd).st_ino


def test_workers_recycle_the_segments_of_batches_the_main_process_freed(db):
    """A worker decodes into the shared segment of a batch the main process
    has dropped instead of a fresh one (whose pages cost more than decoding)."""
    dl = DataLoader(make(db), batch_size=2, sampler=FIRST, num_workers=1, collate_fn=saqa.torch.collate)
    segments = [_segment(batch["images"]) for batch in dl]
    assert len(segments) == 12
    assert len(set(segments)) <= 4  # the segments a worker keeps


def _collate_then_add(items):
    # A user's collate_fn that builds its own dict around saqa's.
    return {**saqa.torch.collate(items), "extra": 1}


def _collate_then_split(items):
    # A user's collate_fn that hands on per-item views of saqa's batch.
    batch = saqa.torch.collate(items)
    return {"id": batch["id"], "images": list(batch["images"].unbind(0))}


@pytest.mark.parametrize("collate", [saqa.torch.collate, _collate_then_add, _collate_then_split])
def test_a_batch_the_main_process_holds_is_never_overwritten(db, collate):
    """Recycling waits until the main process has freed every tensor on a
    segment: views of 12 batches kept past their batch (more than a worker
    keeps segments) still hold their own pixels, whatever the collate_fn."""
    reference = {}
    for batch in DataLoader(make(db), batch_size=2, sampler=FIRST, collate_fn=saqa.torch.collate):
        for id, images in zip(batch["id"], batch["images"]):
            reference[id] = images.clone()
    kept = []
    for batch in DataLoader(make(db), batch_size=2, sampler=FIRST, num_workers=1, collate_fn=collate):
        kept.append((batch["id"][1], batch["images"][1][2:4]))  # the batch itself is dropped
    assert len(kept) == 12
    for id, view in kept:
        assert torch.equal(view, reference[id][2:4])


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


def test_even_ranks_have_equal_lengths(db):
    a = make(db, rank=0, world_size=3, even=True)
    b = make(db, rank=2, world_size=3, even=True)
    assert len(a) == len(b) == a.dataset.total_slots // 3


SCRIPT = """
import json, sys
import torch.distributed as dist
import saqa, saqa.torch
dist.init_process_group("gloo")
ds = saqa.torch.SaqaDataset(saqa.NuScenes(), "train", seed=0, image_size=(64, 36), load_points=False)
ids = [ds[i]["id"] for i in range(len(ds))]
with open(f"{sys.argv[1]}/rank{dist.get_rank()}.json", "w") as f:
    json.dump({"rank": ds.rank, "world": ds.world_size, "ids": ids}, f)
dist.barrier()
dist.destroy_process_group()
"""


def test_torchrun_ranks_are_disjoint_and_together_the_epoch(db, tmp_path):
    script = tmp_path / "ranks.py"
    script.write_text(SCRIPT)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(script), str(tmp_path)]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    ranks = [json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1)]
    assert [r["rank"] for r in ranks] == [0, 1] and all(r["world"] == 2 for r in ranks)
    a, b = set(ranks[0]["ids"]), set(ranks[1]["ids"])
    assert a.isdisjoint(b)
    one = saqa.Dataset(db, "train", seed=0, image_size=(64, 36), load_points=False)
    makeable = {one[i]["id"] for i in range(len(one)) if one.skip_reason(i) is None}
    assert a | b == makeable
    assert len(ranks[0]["ids"]) + len(ranks[1]["ids"]) == one.total_slots
