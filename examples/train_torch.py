"""A small PyTorch model trained on saqa's SP-02 items under torchrun, scored
by saqa's own grounding benchmark.

    torchrun --standalone --nproc_per_node=2 examples/train_torch.py [OUT_DIR]

Each rank reads its own part of every epoch through saqa.torch.TorchDataset
(rank and world size from torch.distributed), DDP (gloo, CPU) averages the
gradients, and rank 0 answers the held-out grounding benchmark
(saqa.bench.grounding on the val split), writes OUT_DIR/predictions.jsonl and
scores it with saqa.eval.grounding. The model: an MLP on the question's
camera and 2D box, the box's mean colour, and the LiDAR points that fall
inside the box (median ego-frame position); it predicts class, centre, size
and yaw. On the bundled example data it trains in about a minute on 2 CPU cores.
"""

import json
import math
import os
import pathlib
import sys
import time

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader

import saqa
import saqa.torch

CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]
CLASSES = ["car", "truck", "construction_vehicle", "bus", "trailer", "barrier", "motorcycle", "bicycle", "pedestrian", "traffic_cone"]
IMAGE = (160, 90)
FULL = (1600.0, 900.0)
N_FEATURES = 6 + 6 + 3 + 5


def features(camera, box, images, cameras, intrinsics, camera_from_ego, points):
    """The model's input for one (camera, 2D box) question."""
    c = cameras.index(camera)
    x1, y1, x2, y2 = box
    f = np.zeros(N_FEATURES, dtype=np.float32)
    f[CAMERAS.index(camera)] = 1.0
    f[6:12] = [x1 / FULL[0], y1 / FULL[1], x2 / FULL[0], y2 / FULL[1], (x2 - x1) / FULL[0], (y2 - y1) / FULL[1]]
    img = images[c]
    sx, sy = img.shape[1] / FULL[0], img.shape[0] / FULL[1]
    crop = img[int(y1 * sy): max(int(y2 * sy), int(y1 * sy) + 1), int(x1 * sx): max(int(x2 * sx), int(x1 * sx) + 1)]
    f[12:15] = crop.reshape(-1, 3).mean(axis=0) / 255.0
    # LiDAR points inside the box's frustum.
    xyz = points[:, :3].astype(np.float64)
    cam = (camera_from_ego[c][:3, :3] @ xyz.T).T + camera_from_ego[c][:3, 3]
    front = cam[:, 2] > 0.5
    uvw = (intrinsics[c] @ cam[front].T).T
    u, v = uvw[:, 0] / uvw[:, 2], uvw[:, 1] / uvw[:, 2]
    inside = (u >= x1) & (u <= x2) & (v >= y1) & (v <= y2)
    hits = xyz[front][inside]
    if len(hits):
        f[15:18] = np.median(hits, axis=0) / 50.0
        f[18] = math.log1p(len(hits)) / 5.0
        f[19] = 1.0
    return f


def item_example(item):
    o = item["target"]["object"]
    x = features(o["camera"], o["box_2d"], item["images"], item["cameras"], item["intrinsics"], item["camera_from_ego"], item["points"])
    yaw = math.radians(o["yaw_deg"])
    y = np.array([o["center"][0] / 50.0, o["center"][1] / 50.0, *(s / 5.0 for s in o["size_lwh"]), math.sin(yaw), math.cos(yaw)], dtype=np.float32)
    return x, y, CLASSES.index(o["class"])


def collate(items):
    xs, ys, cs = zip(*(item_example(it) for it in items))
    return torch.from_numpy(np.stack(xs)), torch.from_numpy(np.stack(ys)), torch.tensor(cs)


class Model(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.body = torch.nn.Sequential(
            torch.nn.Linear(N_FEATURES, 128), torch.nn.ReLU(), torch.nn.Linear(128, 128), torch.nn.ReLU()
        )
        self.box = torch.nn.Linear(128, 7)
        self.cls = torch.nn.Linear(128, len(CLASSES))

    def forward(self, x):
        h = self.body(x)
        return self.box(h), self.cls(h)


def sentence(box, cls, camera):
    x, y = box[0] * 50.0, box[1] * 50.0
    l, w, h = (max(float(v) * 5.0, 0.1) for v in box[2:5])
    yaw = math.degrees(math.atan2(box[5], box[6]))
    return (
        f"The object is a {CLASSES[cls]} in the {camera}, location: ({x:+.1f}, {y:+.1f}), "
        f"length: {l:.1f}, width: {w:.1f}, height: {h:.1f}, angles in degree: {yaw:.1f}."
    )


def main():
    out = pathlib.Path(sys.argv[1] if len(sys.argv) > 1 else "target/train-torch")
    dist.init_process_group("gloo")
    rank, world = dist.get_rank(), dist.get_world_size()
    torch.manual_seed(0)
    db = saqa.Source()
    ds = saqa.torch.TorchDataset(db, "train", seed=0, tasks=["SP-02"], per_sample=8, image_size=IMAGE, even=True,
                                 batch_size=16)
    dl = DataLoader(ds, batch_size=16, num_workers=1, persistent_workers=True, collate_fn=collate)
    model = torch.nn.parallel.DistributedDataParallel(Model())
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    epochs = int(os.environ.get("EPOCHS", "40"))
    t0 = time.time()
    for epoch in range(epochs):
        ds.set_epoch(epoch)
        total, n = 0.0, 0
        for x, y, c in dl:
            box, logits = model(x)
            loss = torch.nn.functional.smooth_l1_loss(box, y) * 10 + torch.nn.functional.cross_entropy(logits, c)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total, n = total + loss.item() * len(x), n + len(x)
        if rank == 0 and (epoch % 10 == 0 or epoch == epochs - 1):
            print(f"epoch {epoch:3d}  loss {total / max(n, 1):.4f}  ({n} items on rank 0, {time.time() - t0:.0f} s)", flush=True)
    if rank == 0:
        bench = saqa.bench.grounding(db, "val")
        frames = {}
        val = saqa.SaqaDataset(db, "val", tasks=["SP-02"], image_size=IMAGE)
        for i in range(len(val)):
            it = val[i]
            frames.setdefault(it["sample_token"], it)
        preds = []
        model.eval()
        with torch.no_grad():
            for r in bench:
                it = frames[r["sample_token"]]
                x = features(r["camera"], r["box_2d"], it["images"], it["cameras"], it["intrinsics"], it["camera_from_ego"], it["points"])
                box, logits = model(torch.from_numpy(x)[None])
                preds.append({"id": r["id"], "prediction": sentence(box[0].tolist(), int(logits[0].argmax()), r["camera"])})
        out.mkdir(parents=True, exist_ok=True)
        with open(out / "predictions.jsonl", "w") as f:
            f.writelines(json.dumps(p) + "\n" for p in preds)
        report = saqa.eval.grounding(preds, bench=bench)
        print(f"held-out grounding ({report['n']} objects): mIoU {report['miou']:.3f}, class accuracy {report['class_accuracy']:.2f}")
        for name, s in report["ranges"].items():
            print(f"  {name:>7} m: {s['count']:3d} objects, mIoU {s['miou']:.3f}")
        print(f"predictions: {out / 'predictions.jsonl'}")
    dist.barrier()
    dist.destroy_process_group()


if __name__ == "__main__":
    main()
