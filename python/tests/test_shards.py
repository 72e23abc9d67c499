"""Shards read back by the libraries that stream them: `webdataset` and
Hugging Face `datasets` read saqa's WebDataset tars and Parquet files, every
sample compared with qa.jsonl and every image with the file a loose run
writes (or reads from the dataroot), byte for byte. And the sharded
generation recipe on Ray (examples/ray_generate.py) and as a Slurm job array
(examples/slurm_generate.sh) equal the single-process run."""

import io
import json
import os
import pathlib
import subprocess
import sys

import pytest

import saqa
from conftest import ROOT

DATAROOT = ROOT / "fixtures" / "nuscenes"


def records(out: pathlib.Path) -> list[dict]:
    return [json.loads(line) for line in (out / "qa.jsonl").read_text().splitlines()]


def image_bytes(loose: pathlib.Path, image: dict) -> bytes:
    root = loose if image["rendered"] else DATAROOT
    return (root / image["path"]).read_bytes()


@pytest.fixture(scope="module")
def loose(tmp_path_factory, db) -> pathlib.Path:
    out = tmp_path_factory.mktemp("loose") / "run"
    saqa.generate(out, db=db, seed=3)
    return out


@pytest.fixture(scope="module")
def wds(tmp_path_factory, db) -> pathlib.Path:
    out = tmp_path_factory.mktemp("wds") / "run"
    saqa.generate(out, db=db, seed=3, format="webdataset", shard_size="4M")
    return out


def shard_files(out: pathlib.Path) -> list[str]:
    index = json.loads((out / "saqa-index.json").read_text())
    return [str(out / s["file"]) for s in index["shards"]]


def test_webdataset_reads_every_sample_and_image(loose, wds):
    webdataset = pytest.importorskip("webdataset")
    want = records(loose)
    assert (wds / "qa.jsonl").read_bytes() == (loose / "qa.jsonl").read_bytes()
    got = list(webdataset.WebDataset(shard_files(wds), shardshuffle=False, empty_check=False))
    assert len(got) == len(want) and len(shard_files(wds)) > 1
    for sample, r in zip(got, want):
        assert saqa.sample_id(sample["__key__"]) == r["id"]
        member = json.loads(sample["json"])
        assert [i["path"] for i in member["images"]] == [f"{sample['__key__']}.{i['camera']}.jpg" for i in r["images"]]
        for image, m in zip(r["images"], member["images"]):
            # The reader names a field in lower case: KEY.CAM_FRONT.jpg is "cam_front.jpg".
            assert sample[m["path"].split(".", 1)[1].lower()] == image_bytes(loose, image), m["path"]
        member["images"] = r["images"]
        assert member == r


def test_hugging_face_datasets_reads_the_webdataset_shards(loose, wds):
    datasets = pytest.importorskip("datasets")
    want = records(loose)
    features = webdataset_features(wds)
    cameras = [k for k in features if k.lower().endswith(".jpg")]
    # The member names' case, as this datasets keeps it or not (4.x: lower case, 5.x: as written).
    assert [c.lower() for c in cameras] == [f"{i['camera'].lower()}.jpg" for i in want[0]["images"]]
    ds = datasets.load_dataset("webdataset", data_files={"train": shard_files(wds)}, split="train", features=features)
    assert len(ds) == len(want)
    assert all(isinstance(ds.features[c], datasets.Image) for c in cameras), ds.features
    assert ds[0][cameras[0]].size[0] > 0, "images decode"
    raw = ds
    for c in cameras:
        raw = raw.cast_column(c, datasets.Image(decode=False))
    for row, r in zip(raw, want):
        assert saqa.sample_id(row["__key__"]) == r["id"]
        member = row["json"]
        assert (member["id"], member["question"], member["answer"]) == (r["id"], r["question"], r["answer"])
        for c, image in zip(cameras, r["images"]):
            assert row[c]["bytes"] == image_bytes(loose, image), (r["id"], c)


def webdataset_features(out: pathlib.Path):
    """The features of saqa's WebDataset samples for `datasets` (the book's recipe): datasets
    infers a JSON member's type from the first five samples, and the records' targets differ
    by task, so the type of every record of the run, as pyarrow unifies them, is given; the
    image fields are named as one streamed sample names them (datasets 4 lower-cases a
    member's field, datasets 5 keeps its case)."""
    import datasets
    import pyarrow as pa

    urls = shard_files(out)
    probe = datasets.load_dataset("webdataset", data_files={"train": urls[:1]}, split="train", streaming=True)
    cameras = [k for k in next(iter(probe)) if k.lower().endswith(".jpg")]
    record = datasets.Features.from_arrow_schema(pa.Table.from_pylist(records(out)).schema)
    features = {"__key__": datasets.Value("string"), "__url__": datasets.Value("string"), "json": dict(record)}
    for c in cameras:
        features[c] = datasets.Image()
    return datasets.Features(features)


@pytest.fixture(scope="module")
def parquet(tmp_path_factory, db) -> pathlib.Path:
    out = tmp_path_factory.mktemp("parquet") / "run"
    saqa.generate(out, db=db, seed=3, format="parquet", shard_size="4M")
    return out


def test_hugging_face_datasets_reads_the_parquet_files_with_their_features(loose, parquet):
    datasets = pytest.importorskip("datasets")
    want = records(loose)
    files = shard_files(parquet)
    assert len(files) > 1 and all(f.endswith(".parquet") for f in files)
    ds = datasets.load_dataset("parquet", data_files={"train": files}, split="train")
    assert isinstance(ds.features["images"], (datasets.Sequence, getattr(datasets, "List", datasets.Sequence)))
    assert isinstance(ds.features["images"].feature, datasets.Image)
    assert len(ds) == len(want)
    raw = ds.cast_column("images", datasets.List(datasets.Image(decode=False)))
    for row, raw_row, r in zip(ds, raw, want):
        assert (row["id"], row["task"], row["question"], row["answer"]) == (r["id"], r["task"], r["question"], r["answer"])
        assert json.loads(row["target"]) == r["target"]
        assert json.loads(row["record"]) == r
        assert len(row["images"]) == 6 and row["images"][0].size[0] > 0
        for image, got in zip(r["images"], raw_row["images"]):
            assert got["bytes"] == image_bytes(loose, image) and got["path"] == image["path"]
        assert row["messages"] == [
            {"role": "user", "content": "<image>" * 6 + r["question"]},
            {"role": "assistant", "content": r["answer"]},
        ]


def test_export_packs_a_loose_run_as_generate_does(loose, wds, parquet, tmp_path):
    for fmt, made in [("webdataset", wds), ("parquet", parquet)]:
        out = tmp_path / fmt
        s = saqa.export(loose / "qa.jsonl", fmt, out, shard_size="4M")
        assert s["records"] == len(records(loose))
        for f in shard_files(made):
            rel = pathlib.Path(f).relative_to(made)
            assert (out / rel).read_bytes() == pathlib.Path(f).read_bytes(), rel


@pytest.mark.slow
def test_generation_on_ray_equals_the_single_process_run(loose, wds, tmp_path):
    pytest.importorskip("ray")
    for fmt, whole in [("jsonl", loose), ("webdataset", wds)]:
        out = tmp_path / fmt
        size = ["--shard-size", "4M"] if fmt == "webdataset" else []
        p = subprocess.run(
            [sys.executable, str(ROOT / "examples" / "ray_generate.py"), "--parts", "3", "--cpus", "2",
             "--format", fmt, *size, "--seed", "3", "--out", str(out)],
            capture_output=True, text=True, timeout=600,
        )
        assert p.returncode == 0, p.stdout + p.stderr
        combined = out / "combined"
        assert (combined / "qa.jsonl").read_bytes() == (whole / "qa.jsonl").read_bytes()
        assert (combined / "summary.json").read_bytes() == (whole / "summary.json").read_bytes()
        if fmt == "webdataset":
            assert members(combined) == members(whole)


def members(out: pathlib.Path) -> list[tuple[str, bytes]]:
    import tarfile

    got = []
    for f in shard_files(out):
        with tarfile.open(f) as t:
            got += [(m.name, t.extractfile(m).read()) for m in t.getmembers()]
    return got


def test_the_slurm_job_array_body_run_locally_equals_the_single_process_run(loose, saqa_bin, tmp_path):
    script = ROOT / "examples" / "slurm_generate.sh"
    env = dict(os.environ, SAQA=str(saqa_bin), PARTS="3", OUT=str(tmp_path), SAQA_ARGS="--seed 3")
    for k in range(3):
        p = subprocess.run(["bash", str(script)], env=dict(env, SLURM_ARRAY_TASK_ID=str(k)), capture_output=True, text=True)
        assert p.returncode == 0, p.stdout + p.stderr
    p = subprocess.run(["bash", str(script), "combine"], env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (tmp_path / "combined" / "qa.jsonl").read_bytes() == (loose / "qa.jsonl").read_bytes()


def test_a_shard_size_that_is_not_a_size_is_refused(db, tmp_path):
    with pytest.raises(saqa.SaqaError, match="expected a byte count"):
        saqa.generate(tmp_path / "o", db=db, format="webdataset", shard_size="big")
    with pytest.raises(saqa.SaqaError, match="shard_size"):
        saqa.generate(tmp_path / "o", db=db, format="webdataset", shard_size=1.5)
    assert not (tmp_path / "o").exists()


def test_parquet_files_stay_within_the_shard_size_footer_included(db, tmp_path):
    for size in (600_000, 1_000_000, 2_500_000):
        out = tmp_path / f"pq-{size}"
        saqa.generate(out, db=db, seed=3, tasks=["SP-02", "SP-03", "SR-03"], format="parquet", shard_size=size)
        index = json.loads((out / "saqa-index.json").read_text())
        assert len(index["shards"]) > 1, size
        for s in index["shards"]:
            real = (out / s["file"]).stat().st_size
            assert real == s["bytes"]
            # A lone sample larger than the size is the one file allowed over it.
            assert real <= size or s["samples"] == 1, (size, s)


def test_an_exported_shard_folder_holds_the_runs_qa_jsonl_and_summary(loose, wds, tmp_path):
    out = tmp_path / "exported"
    s = saqa.export(loose / "qa.jsonl", "webdataset", out, shard_size="4M")
    for f in ("qa.jsonl", "summary.json", "saqa-run.json", "saqa-index.json"):
        assert f in s["files"] and (out / f).read_bytes() == (wds / f).read_bytes(), f
