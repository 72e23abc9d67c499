"""LVLDrive's wiring: the Gradual Fusion Q-Former's carrier tokens, projected to
the language model's width, in a Hugging Face vision-language model's input
sequence beside its image tokens, trained on saqa's loader (images and LiDAR
points) under torchrun with DDP, and scored by saqa's own SA-QA evaluator.

    torchrun --standalone --nproc_per_node=2 examples/lvldrive_torch.py --out OUT [--steps 40]

The VLM is LLaVA (`LlavaForConditionalGeneration`): by default a tiny one
built from its config classes (a CLIP vision tower and a Llama language
model, random weights, no download, a byte-level vocabulary), so it runs on
2 CPU cores in a minute; the sequence is

    [LLaVA's projected image tokens of the six cameras] [Q-Former carrier tokens] [question] [answer]

with the loss on the answer. The Q-Former (`saqa.torch.GradualFusionQFormer`)
reads the vision tower's patch features as its image features (with each
patch's PETR frustum from the loader's intrinsics and extrinsics) and the
sweep's points as its point features; its gates start at zero, so at step 0
the points change nothing. Rank 0 then answers the val split's questions
(greedy decoding) and scores them with `saqa.eval.qa`; OUT/report.json holds
the losses and the scores. The book's model chapter says how to use a real
checkpoint (`--model llava-hf/llava-1.5-7b-hf`).
"""

import argparse
import json
import math
import os
import pathlib
import sys

import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import DataLoader

import saqa
import saqa.torch as st

TASKS = ["SP-01", "SR-02"]  # text-only tasks: the cameras are the dataroot's images
IMAGE = 64  # the tiny vision tower's input side
EOS, PAD, VOCAB = 256, 257, 260  # the byte-level vocabulary of the tiny model
MAX_POINTS = 256


def tiny_vlm():
    from transformers import CLIPVisionConfig, LlamaConfig, LlavaConfig, LlavaForConditionalGeneration

    vision = CLIPVisionConfig(
        hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2, image_size=IMAGE, patch_size=16
    )
    text = LlamaConfig(
        hidden_size=64, intermediate_size=128, num_hidden_layers=2, num_attention_heads=4, num_key_value_heads=4,
        vocab_size=VOCAB, max_position_embeddings=1024,
    )
    return LlavaForConditionalGeneration(LlavaConfig(vision_config=vision, text_config=text, image_token_index=VOCAB - 1))


def encode(text: str) -> list[int]:
    return list(text.encode("utf-8"))


def decode(ids: list[int]) -> str:
    return bytes(i for i in ids if i < 256).decode("utf-8", errors="replace")


def frustum(intrinsic, camera_from_ego, grid, depth_bins):
    """Each patch's PETR frustum (`saqa.torch.frustum_points`). The loader's intrinsics are in
    the camera's own pixels, and the image the grid divides is taken as twice the principal
    point (the image centre, to a few pixels, on nuScenes cameras)."""
    size = (2 * float(intrinsic[0, 2]), 2 * float(intrinsic[1, 2]))
    return st.frustum_points(intrinsic, torch.linalg.inv(camera_from_ego.double()), size, grid, depth_bins)


class LVLDrive(nn.Module):
    """A VLM with the Q-Former's carrier tokens beside its image tokens."""

    def __init__(self, vlm, qformer_cfg):
        super().__init__()
        self.vlm = vlm
        vision_dim = vlm.config.vision_config.hidden_size
        self.qformer = st.GradualFusionQFormer(qformer_cfg)
        self.image_in = nn.Linear(vision_dim, qformer_cfg.d_model)
        self.point_in = nn.Linear(4, qformer_cfg.d_model)

    def prefix(self, batch):
        """The image tokens and the carrier tokens, [B, 6 * patches + n_carrier, width]."""
        images = batch["images"]  # (B, 6, H, W, 3) uint8
        b = images.shape[0]
        px = images.flatten(0, 1).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        patches = self.vlm.model.vision_tower(px).last_hidden_state[:, 1:]  # (B*6, P, vision)
        image_tokens = self.vlm.model.multi_modal_projector(patches).reshape(b, -1, self.vlm.config.text_config.hidden_size)
        g = int(math.isqrt(patches.shape[1]))
        fr = torch.stack([
            torch.cat([frustum(batch["intrinsics"][i, c], batch["camera_from_ego"][i, c], (g, g),
                               self.qformer.cfg.depth_bins) for c in range(6)])
            for i in range(b)
        ]).float()
        feats = self.image_in(patches.reshape(b, -1, patches.shape[-1]))
        pts = torch.zeros(b, MAX_POINTS, 4)
        for i, p in enumerate(batch["points"]):
            p = p[torch.linspace(0, len(p) - 1, min(MAX_POINTS, len(p))).long()] if len(p) else p
            pts[i, : len(p)] = p
        xyz = st.normalise(pts[..., :3].double())
        out = self.qformer(feats, fr, points=(self.point_in(pts), xyz))
        return torch.cat([image_tokens, out["llm_tokens"]], 1)

    def logits(self, prefix, ids):
        embed = self.vlm.get_input_embeddings()(ids)
        hidden = self.vlm.model.language_model(inputs_embeds=torch.cat([prefix, embed], 1)).last_hidden_state
        return self.vlm.lm_head(hidden[:, prefix.shape[1]:])

    def forward(self, batch):
        """The mean cross-entropy of the answers, given image, carrier and question tokens."""
        prefix = self.prefix(batch)
        seqs, targets = [], []
        for q, a in zip(batch["question"], batch["answer"]):
            q_ids, a_ids = encode(q), encode(a) + [EOS]
            seqs.append(q_ids + a_ids)
            targets.append([-100] * len(q_ids) + a_ids)
        n = max(map(len, seqs))
        ids = torch.tensor([s + [PAD] * (n - len(s)) for s in seqs])
        tgt = torch.tensor([t + [-100] * (n - len(t)) for t in targets])
        logits = self.logits(prefix, ids)
        # Token t predicts token t + 1.
        return nn.functional.cross_entropy(logits[:, :-1].reshape(-1, VOCAB), tgt[:, 1:].reshape(-1))

    @torch.no_grad()
    def answer(self, batch, max_new=48):
        """Greedy answers to the batch's questions (one at a time)."""
        prefix = self.prefix(batch)
        answers = []
        for i, q in enumerate(batch["question"]):
            ids = encode(q)
            new = []
            for _ in range(max_new):
                nxt = int(self.logits(prefix[i : i + 1], torch.tensor([ids + new]))[0, -1].argmax())
                if nxt == EOS:
                    break
                new.append(nxt)
            answers.append(decode(new))
        return answers


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--batch-size", type=int, default=2)
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    distributed = "WORLD_SIZE" in os.environ
    if distributed:
        dist.init_process_group("gloo")
    rank = dist.get_rank() if distributed else 0
    torch.manual_seed(args.seed)  # the same initial weights on every rank
    torch.set_num_threads(1)

    db = saqa.Source()
    cfg = st.QFormerConfig(d_model=32, n_heads=4, n_layers=2, n_carrier=8, n_instance=8, n_propagated=0,
                           n_memory=0, ffn_dim=64, n_classes=10, llm_dim=64, pe_freqs=4, depth_bins=4)
    model = LVLDrive(tiny_vlm(), cfg)
    ddp = nn.parallel.DistributedDataParallel(model, find_unused_parameters=True) if distributed else model
    opt = torch.optim.AdamW(ddp.parameters(), lr=args.lr)
    ds = st.TorchDataset(db, split="train", seed=args.seed, tasks=TASKS, image_size=(IMAGE, IMAGE), batch_size=args.batch_size)
    losses, step, epoch = [], 0, 0
    while step < args.steps:
        ds.set_epoch(epoch)
        for batch in DataLoader(ds, batch_size=args.batch_size, collate_fn=st.collate):
            loss = ddp(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(loss.item())
            step += 1
            if step == args.steps:
                break
        epoch += 1

    if rank == 0:
        args.out.mkdir(parents=True, exist_ok=True)
        # The val split's questions as `saqa generate` writes them, each answered from its
        # sample's cameras and points (text-only tasks: the images are the dataroot's).
        val = args.out / "val"
        saqa.generate(val, db=db, split="val", tasks=TASKS, seed=args.seed, force=True)
        records = [json.loads(line) for line in open(val / "qa.jsonl")]
        sensors = {}
        vds = st.TorchDataset(db, split="val", seed=args.seed, tasks=TASKS, image_size=(IMAGE, IMAGE), rank=0, world_size=1)
        for i in range(len(vds)):
            it = vds[i]
            sensors.setdefault(it["sample_token"], it)
        model.eval()
        predictions = []
        for r in records:
            it = dict(sensors[r["sample_token"]], question=r["question"], answer=r["answer"])
            [answer] = model.answer(st.collate([it]))
            predictions.append({"id": r["id"], "prediction": answer})
        with open(args.out / "answers.jsonl", "w") as f:
            f.writelines(json.dumps(p) + "\n" for p in predictions)
        scores = saqa.eval.qa(args.out / "answers.jsonl", qa=val / "qa.jsonl")
        k = max(1, len(losses) // 5)
        report = {
            "steps": len(losses),
            "world_size": dist.get_world_size() if distributed else 1,
            "loss_first": sum(losses[:k]) / k,
            "loss_last": sum(losses[-k:]) / k,
            "gates": model.qformer.gates(),
            "answers": len(predictions),
            "eval": scores,
        }
        (args.out / "report.json").write_text(json.dumps(report, indent=1) + "\n")
        print(json.dumps({x: report[x] for x in ("steps", "world_size", "loss_first", "loss_last", "answers")}))
    if distributed:
        dist.destroy_process_group()
    return 0


if __name__ == "__main__":
    sys.exit(main())
