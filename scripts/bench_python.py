"""The Python package against the native loader (run by scripts/bench-python).

Prints a Markdown table: items per second through a DataLoader (num_workers
0 and 2, batches of 16, collate included) against the native Rust loader on
the same split and threads, and image_size=(448, 252) against a full-size
decode followed by a resize (torch bilinear)."""

import json
import subprocess
import sys
import time

import torch
from torch.utils.data import DataLoader

import saqa
import saqa.torch

EPOCHS = int(sys.argv[2]) if len(sys.argv) > 2 else 2
NATIVE = sys.argv[1]


def native(size=None):
    args = [NATIVE, str(EPOCHS)] + ([str(size[0]), str(size[1])] if size else [])
    out = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)
    return out["items"] / out["seconds"]


def python_loader(workers, size=None, resize_to=None):
    ds = saqa.torch.TorchDataset(saqa.Source(), "train", seed=0, image_size=size, batch_size=16)
    dl = DataLoader(ds, batch_size=16, num_workers=workers, persistent_workers=workers > 0, collate_fn=saqa.torch.collate)
    # One whole epoch outside the timing: workers started, their tables
    # loaded and their segments made (a `break` would leave prefetched
    # batches in flight, decoded and thrown away inside the timing).
    ds.set_epoch(EPOCHS)
    for _ in dl:
        pass
    del _
    t0, n = time.perf_counter(), 0
    for e in range(EPOCHS):
        ds.set_epoch(e)
        for batch in dl:
            if resize_to is not None:
                imgs = batch["images"].flatten(0, 1).permute(0, 3, 1, 2).float()
                torch.nn.functional.interpolate(imgs, size=(resize_to[1], resize_to[0]), mode="bilinear")
            n += len(batch["id"])
    return n / (time.perf_counter() - t0)


rows = []
full_native = native()
for w in (0, 2):
    py = python_loader(w)
    rows.append((f"full size, DataLoader num_workers={w}", py, full_native))
small = (448, 252)
resized = python_loader(0, size=small)
resized_workers = python_loader(2, size=small)
decode_resize = python_loader(0, resize_to=small)
small_native = native(small)
print("| what | items/s | against | ratio |")
print("|---|---|---|---|")
for name, py, nat in rows:
    print(f"| {name} | {py:.1f} | native loader {nat:.1f} | {py / nat:.2f}x |")
print(f"| image_size=(448, 252), num_workers=0 | {resized:.1f} | full decode + resize {decode_resize:.1f} | {resized / decode_resize:.2f}x |")
print(f"| image_size=(448, 252), num_workers=0 | {resized:.1f} | native loader at that size {small_native:.1f} | {resized / small_native:.2f}x |")
print(f"| image_size=(448, 252), num_workers=2 | {resized_workers:.1f} | native loader at that size {small_native:.1f} | {resized_workers / small_native:.2f}x |")
