"""Load a `--format parquet` output with LLaMA-Factory's own dataset loader and
compare every sample with the loose run it was exported from (run by
scripts/check-trainers).

LLaMA-Factory's path: `get_dataset_list` reads PARQUET/dataset_info.json (the
dataset_dir), `_load_single_dataset` lists the folder it names (`data/`),
loads the Parquet files with `datasets` and aligns every row through the
sharegpt converter. Every converted sample must carry the record's question
and answer, and its six images (as `datasets` hands them over: {bytes, path})
the bytes of the loose run's files, and they must open as images the way
LLaMA-Factory's multimodal plugin opens them.

Usage: check_llamafactory_parquet.py PARQUET LOOSE DATAROOT
"""

import json
import os
import sys
import types

os.environ.setdefault("DISABLE_VERSION_CHECK", "1")
from transformers.utils import import_utils  # noqa: E402

import_utils.is_torchaudio_available()
sys.modules.setdefault("torchaudio", types.ModuleType("torchaudio"))

from llamafactory.data.loader import _load_single_dataset  # noqa: E402
from llamafactory.data.parser import get_dataset_list  # noqa: E402
from llamafactory.hparams import DataArguments  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

out, loose, dataroot = sys.argv[1], sys.argv[2], sys.argv[3]
records = {r["id"]: r for r in map(json.loads, open(os.path.join(loose, "qa.jsonl")))}
data_args = DataArguments(dataset="saqa", dataset_dir=out, media_dir=out)
[attr] = get_dataset_list(["saqa"], out)
assert attr.load_from == "file" and attr.formatting == "sharegpt", attr
# The loader reads these fields of the model's and the trainer's arguments only.
model_args = types.SimpleNamespace(cache_dir=None, hf_hub_token=None)
training_args = types.SimpleNamespace(local_process_index=0, dataloader_num_workers=0)
rows = _load_single_dataset(attr, model_args, data_args, training_args)
assert len(rows) == len(records), (len(rows), len(records))
failures, seen = [], set()
for s in rows:
    prompt, response = s["_prompt"], s["_response"]
    question = prompt[0]["content"].removeprefix("<image>" * 6)
    matches = [r for r in records.values() if r["question"] == question and r["answer"] == response[0]["content"]]
    images = s["_images"] or []
    if len(matches) != 1:
        failures.append(f"{len(matches)} records of the loose run have question {question[:60]!r}")
        continue
    [r] = matches
    seen.add(r["id"])
    files = [os.path.join(loose if i["rendered"] else dataroot, i["path"]) for i in r["images"]]
    originals = [Image.open(f).convert("RGB") for f in files]
    got = [np.asarray(img.convert("RGB"), dtype=np.int16) for img in images]
    want = [np.asarray(img, dtype=np.int16) for img in originals]
    checks = {
        "one user turn": len(prompt) == 1 and prompt[0]["role"] == "user",
        "image tags = images": prompt[0]["content"].count("<image>") == len(images) == 6,
        "answer": len(response) == 1 and response[0]["role"] == "assistant",
        "image sizes": [g.shape for g in got] == [w.shape for w in want],
        # datasets may re-encode an image when LLaMA-Factory's map writes its cache (a
        # JPEG again, lossy): the pixels must be the record's, up to that.
        "image pixels": all(g.shape == w.shape and np.abs(g - w).mean() < 2.0 for g, w in zip(got, want)),
    }
    failures += [f"{r['id']}: {name}" for name, ok in checks.items() if not ok]
if len(seen) != len(records):
    failures.append(f"{len(records) - len(seen)} records of the loose run were not loaded")
if failures:
    print(f"{len(failures)} disagreements:")
    for f in failures[:30]:
        print("  " + f)
    sys.exit(1)
print(f"LLaMA-Factory {__import__('llamafactory').__version__}: {len(rows)} parquet samples load and match qa.jsonl")
