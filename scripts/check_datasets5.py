"""The book's `datasets` recipe (docs/src/shards.md) on a webdataset run with
the installed `datasets`: every sample once, in order, its record's id,
question and answer, and every image's bytes equal to the file a loose run
reads or writes (scripts/check-datasets5 runs it with datasets 5.2.0)."""

import json
import pathlib
import sys

import datasets
import pyarrow as pa

out, dataroot = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
index = json.load(open(out / "saqa-index.json"))
urls = [str(out / s["file"]) for s in index["shards"]]
records = [json.loads(line) for line in open(out / "qa.jsonl")]
# The recipe, as the book writes it.
probe = datasets.load_dataset("webdataset", data_files={"train": urls[:1]}, split="train", streaming=True)
cameras = [k for k in next(iter(probe)) if k.lower().endswith(".jpg")]
features = datasets.Features({"__key__": datasets.Value("string"), "__url__": datasets.Value("string"),
    "json": dict(datasets.Features.from_arrow_schema(pa.Table.from_pylist(records).schema)),
    **{c: datasets.Image() for c in cameras}})
ds = datasets.load_dataset("webdataset", data_files={"train": urls}, split="train", features=features)
# The stored bytes, undecoded.
raw = ds
for c in cameras:
    raw = raw.cast_column(c, datasets.Image(decode=False))
assert len(raw) == len(records), (len(raw), len(records))
assert [c.lower() for c in cameras] == [f"{i['camera'].lower()}.jpg" for i in records[0]["images"]], cameras
for row, r in zip(raw, records):
    member = row["json"]
    assert (member["id"], member["question"], member["answer"]) == (r["id"], r["question"], r["answer"]), r["id"]
    for c, image in zip(cameras, r["images"]):
        got = row[c]["bytes"] if row[c] is not None else None
        assert got, f"{r['id']}: no image under {c}"
        if image["rendered"]:
            # A render exists only inside the shard: a whole JPEG.
            assert got[:2] == b"\xff\xd8" and got[-2:] == b"\xff\xd9", (r["id"], c)
        else:
            assert got == (dataroot / image["path"]).read_bytes(), (r["id"], c)
print(f"datasets {datasets.__version__}: {len(raw)} samples of {len(urls)} shards load with the book's recipe, "
      f"image fields {cameras[0]} ... read")
