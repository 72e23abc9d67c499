"""Load a `saqa generate --format sharegpt` output with LLaMA-Factory's own data
code and compare every sample with qa.jsonl (run by scripts/check-trainers).

LLaMA-Factory's path: `get_dataset_list` reads OUT/dataset_info.json (OUT is the
dataset_dir), `datasets.load_dataset("json", ...)` reads the file it names, and
the sharegpt converter turns each row into prompt / response / images, joining
image paths to `media_dir`. Every converted sample must carry the record's
question and answer and resolve every image to the file qa.jsonl names.

Usage: check_llamafactory.py OUT DATAROOT
"""

import json
import os
import sys
import types

# Only the data code runs here: LLaMA-Factory's check of its training
# dependencies (trl, ...) is its own switch to turn off.
os.environ.setdefault("DISABLE_VERSION_CHECK", "1")

# LLaMA-Factory's data package imports torchaudio for audio samples at import
# time; its wheel pins a torch other than the test venv's, and no audio is
# loaded here, so an empty module stands in for it (after transformers has
# noted, and cached, that torchaudio is not installed).
from transformers.utils import import_utils  # noqa: E402

import_utils.is_torchaudio_available()
sys.modules.setdefault("torchaudio", types.ModuleType("torchaudio"))

from datasets import load_dataset
from llamafactory.data.converter import get_dataset_converter
from llamafactory.data.parser import get_dataset_list
from llamafactory.hparams import DataArguments

out, dataroot = sys.argv[1], sys.argv[2]
records = [json.loads(line) for line in open(os.path.join(out, "qa.jsonl"))]
data_args = DataArguments(dataset="saqa", dataset_dir=out, media_dir=out)
[attr] = get_dataset_list(["saqa"], out)
assert attr.load_from == "file" and attr.formatting == "sharegpt", attr
rows = load_dataset("json", data_files=[os.path.join(out, attr.dataset_name)], split="train")
convert = get_dataset_converter(attr.formatting, attr, data_args)
failures = []
assert len(rows) == len(records), (len(rows), len(records))
for row, r in zip(rows, records):
    s = convert(row)
    prompt, response = s["_prompt"], s["_response"]
    expected_files = [
        os.path.realpath(os.path.join(out if i["rendered"] else dataroot, i["path"])) for i in r["images"]
    ]
    images = [os.path.realpath(p) for p in s["_images"] or []]
    checks = {
        "one user turn": len(prompt) == 1 and prompt[0]["role"] == "user",
        "question": prompt[0]["content"] == "<image>" * len(r["images"]) + r["question"],
        "image tags = images": prompt[0]["content"].count("<image>") == len(images) == 6,
        "answer": len(response) == 1 and response[0]["role"] == "assistant" and response[0]["content"] == r["answer"],
        "images resolve to qa.jsonl's files": images == expected_files and all(map(os.path.isfile, images)),
    }
    failures += [f"{r['id']}: {name}" for name, ok in checks.items() if not ok]
if failures:
    print(f"{len(failures)} disagreements:")
    for f in failures[:30]:
        print("  " + f)
    sys.exit(1)
print(f"LLaMA-Factory {__import__('llamafactory').__version__}: {len(rows)} sharegpt samples load and match qa.jsonl")
