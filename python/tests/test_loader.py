"""Python items are the Rust loader's bit for bit; every index yields an
item; pickling and image_size behave."""

import hashlib
import json
import pickle

import numpy as np
import pytest

import saqa
from conftest import ROOT, run


def sha(a: np.ndarray, dtype: str) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=dtype).tobytes()).hexdigest()


@pytest.mark.parametrize(
    "seed,epoch,rank,world,n,size",
    [(0, 0, 0, 1, 6, None), (3, 2, 1, 2, 4, None), (1, 1, 0, 1, 5, (448, 252))],
)
def test_items_equal_the_rust_loader(db, digests_bin, seed, epoch, rank, world, n, size):
    args = [digests_bin, seed, epoch, rank, world, n] + (list(size) if size else [])
    _, out, _ = run(args, cwd=ROOT)
    expected = [json.loads(line) for line in out.splitlines()]
    assert len(expected) == n
    ds = saqa.SaqaDataset(db, "train", seed=seed, rank=rank, world_size=world, image_size=size)
    for i, want in enumerate(expected):
        got = ds.get(epoch, i)
        for key in ("id", "index", "task", "question", "answer", "target"):
            assert got[key] == want[key], (i, key)
        assert [list(img.shape[:2]) for img in got["images"]] == want["shapes"]
        assert [sha(img, "u1") for img in got["images"]] == want["images"]
        assert sha(got["points"], "<f4") == want["points"]
        assert sha(got["intrinsics"], "<f8") == want["intrinsics"]
        assert sha(got["camera_from_ego"], "<f8") == want["camera_from_ego"]
        assert len(got["cameras"]) == 6 and len(set(got["cameras"])) == 6


def test_every_index_yields_an_item_and_skips_are_served_by_another(db):
    ds = saqa.SaqaDataset(db, "train", seed=0, image_size=(64, 36), load_points=False)
    skipped = [i for i in range(len(ds)) if ds.skip_reason(i) is not None]
    assert skipped, "the example data has slots that cannot be made"
    for i in skipped[:5]:
        item = ds[i]
        assert item["index"] != i
        assert ds.skip_reason(item["index"]) is None
    assert ds[-1]["index"] in range(len(ds))
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_epochs_redraw_and_set_epoch_selects_one(db):
    ds = saqa.SaqaDataset(db, "train", seed=0, image_size=(64, 36), load_points=False)
    a = [ds[i]["id"] for i in range(8)]
    ds.set_epoch(1)
    b = [ds[i]["id"] for i in range(8)]
    assert a != b
    assert b == [ds.get(1, i)["id"] for i in range(8)]
    assert [it["id"] for it in ds.__getitems__(range(8))] == b


def test_dataset_pickles_and_reopens(db):
    ds = saqa.SaqaDataset(db, "train", seed=4, image_size=(64, 36))
    ds.set_epoch(3)
    again = pickle.loads(pickle.dumps(ds))
    assert len(again) == len(ds) and again.epoch == 3
    x, y = ds[5], again[5]
    assert x["id"] == y["id"] and x["question"] == y["question"]
    assert all(np.array_equal(p, q) for p, q in zip(x["images"], y["images"]))


def test_image_size_gives_the_shape_and_keeps_the_prompt_visible(db):
    w, h = 448, 252
    ds = saqa.SaqaDataset(db, "train", seed=0, tasks=["SP-03", "SP-04"], image_size=(w, h), load_points=False)
    seen = {"SP-03": 0, "SP-04": 0}
    for i in range(len(ds)):
        item = ds[i]
        assert all(img.shape == (h, w, 3) and img.dtype == np.uint8 for img in item["images"])
        for img, prompts, cam in zip(item["images"], item["prompts"], item["cameras"]):
            for p in prompts:
                if "tip" in p:  # an arrow: red pixels around its tip, in the resized image
                    sx, sy = w / 1600, h / 900
                    x, y = int(p["tip"][0] * sx), int(p["tip"][1] * sy)
                    patch = img[max(0, y - 6): y + 7, max(0, x - 6): x + 7].reshape(-1, 3)
                    assert ((patch[:, 0] > 200) & (patch[:, 1] < 60) & (patch[:, 2] < 60)).any(), (item["id"], cam)
                    seen["SP-03"] += 1
                else:  # a mask: the box is filled grey
                    x1, y1, x2, y2 = p["box_2d"]
                    sx, sy = w / 1600, h / 900
                    cx, cy = int((x1 + x2) / 2 * sx), int((y1 + y2) / 2 * sy)
                    assert tuple(img[cy, cx]) == (127, 127, 127), (item["id"], cam)
                    seen["SP-04"] += 1
        if all(v >= 3 for v in seen.values()):
            break
    assert all(v >= 1 for v in seen.values()), seen


def test_bad_arguments_raise_saqa_error_with_a_one_string_constructor(db):
    with pytest.raises(saqa.SaqaError, match="no split"):
        saqa.SaqaDataset(db, "nope")
    with pytest.raises(saqa.SaqaError, match="unknown task"):
        saqa.SaqaDataset(db, "train", tasks=["SP-09"])
    with pytest.raises(saqa.SaqaError, match="rank"):
        saqa.SaqaDataset(db, "train", rank=2, world_size=2)
    e = saqa.SaqaError("a message")
    assert isinstance(e, ValueError) and str(type(e)(str(e))) == "a message"
    with pytest.raises(saqa.SaqaError, match="not a folder"):
        saqa.Source(dataroot="/no/such/folder")


@pytest.mark.parametrize(
    "kwargs,words",
    [
        (dict(image_size="448x252"), "image_size '448x252': expected (width, height)"),
        (dict(image_size=(448.7, 252)), "image_size width 448.7: expected a whole number"),
        (dict(image_size=(448, 252, 3)), "image_size (448, 252, 3): expected (width, height)"),
        (dict(tasks="SP-01"), "tasks 'SP-01': expected a list of task codes"),
        (dict(seed=-1), "seed -1: expected a whole number >= 0"),
        (dict(per_sample=-2), "per_sample -2: expected a whole number >= 0"),
        (dict(rank=-1, world_size=2), "rank -1: expected a whole number >= 0"),
        (dict(seed=True), "seed True: expected a whole number"),
    ],
)
def test_python_arguments_are_converted_exactly_or_refused(db, kwargs, words):
    with pytest.raises(saqa.SaqaError) as e:
        saqa.SaqaDataset(db, "train", **kwargs)
    assert str(e.value).startswith(words), str(e.value)


def test_indices_epochs_and_db_of_the_wrong_kind_are_refused(db):
    import numpy as np

    ds = saqa.SaqaDataset(db, "train", image_size=(32, 18))
    for index in ("1", 1.9):
        with pytest.raises(TypeError):
            ds[index]
    assert ds[np.int64(1)]["id"] == ds[1]["id"]
    for epoch in (-1, 1.5):
        with pytest.raises(saqa.SaqaError, match="epoch"):
            ds.set_epoch(epoch)
    with pytest.raises(saqa.SaqaError, match="epoch -1"):
        ds.get(-1, 0)
    with pytest.raises(TypeError, match="db must be a saqa.Source, not str"):
        saqa.SaqaDataset("fixtures", "train")
    with pytest.raises(saqa.SaqaError, match="map_dir is given but map=False"):
        saqa.bench.planning(db, map=False, map_dir="/tmp")


def test_nuscenes_inspect_is_the_cli_json(db, saqa_bin):
    token = db.sample_tokens("train")[3]
    cmd = [saqa_bin, "inspect", "--dataroot", db.dataroot, "--sample", token, "--openlane", ROOT / "fixtures/openlane"]
    _, out, _ = run(cmd)
    assert db.inspect(token) == json.loads(out)
    report = db.report()
    assert report["records"]["scene"] == 3 and report["lanes"] is True


def test_a_batch_too_big_for_memory_is_a_memory_error_not_an_abort(db):
    ds = saqa.SaqaDataset(db, "train", image_size=(4096, 4096), load_points=False)
    with pytest.raises(MemoryError, match="could not be allocated"):
        ds.get_many(0, [0] * 4000)  # 4000 x 6 x 4096 x 4096 x 3 bytes: 1.2 TB
    assert ds.get_many(0, [0])[0]["images"][0].shape == (4096, 4096, 3)


def test_blind_items_are_the_same_pairs_on_grey_images_without_points(db):
    seeing = saqa.SaqaDataset(db, "train", seed=3, image_size=(160, 90))
    blind = saqa.SaqaDataset(db, "train", seed=3, image_size=(160, 90), blind=True)
    assert len(seeing) == len(blind)
    for i in range(0, len(seeing), 5):
        a, b = seeing[i], blind[i]
        for k in ("id", "question", "answer", "target", "prompts"):
            assert a[k] == b[k], (i, k)
        assert len(a["points"]) > 0 and b["points"].shape == (0, 4) and b["points"].dtype == np.float32
        for img, prompts in zip(b["images"], b["prompts"]):
            grey = (img == 64).all(axis=-1)
            assert grey.all() if not prompts else (grey.any() and not grey.all())


def test_sp01_yes_sets_the_wanted_answer_as_generate_does(db, tmp_path):
    ds = saqa.SaqaDataset(db, "train", seed=1, tasks=["SP-01"], sp01_yes=0.0)
    assert len(ds) > 0 and all(ds[i]["answer"] == "No" for i in range(len(ds)))
    saqa.generate(tmp_path / "out", split="train", db=db, tasks=["SP-01"], images=False, sp01_yes=1.0)
    records = [json.loads(line) for line in (tmp_path / "out/qa.jsonl").read_text().splitlines()]
    assert records and all(r["answer"] == "Yes" for r in records)
    for bad in (1.5, -0.1, float("nan")):
        with pytest.raises(saqa.SaqaError, match="sp01_yes"):
            saqa.SaqaDataset(db, "train", sp01_yes=bad)
    for bad in ("0.5", True):
        with pytest.raises(saqa.SaqaError, match="sp01_yes"):
            saqa.SaqaDataset(db, "train", sp01_yes=bad)


def test_per_task_sets_the_mix_as_the_cli_does(db, tmp_path, saqa_bin):
    tasks = ["SP-02", "SP-03"]
    saqa.generate(tmp_path / "py", split="val", db=db, tasks=tasks, images=False, per_task={"SP-02": 2})
    run([saqa_bin, "generate", "--split", "val", "--tasks", "SP-02,SP-03", "--no-images", "--per-sample", "SP-02=2", "--out", tmp_path / "cli"], cwd=ROOT)
    assert (tmp_path / "py/qa.jsonl").read_bytes() == (tmp_path / "cli/qa.jsonl").read_bytes()
    ds = saqa.SaqaDataset(db, "val", tasks=tasks, per_task={"SP-02": 2}, load_points=False)
    plain = saqa.SaqaDataset(db, "val", tasks=tasks, load_points=False)
    assert ds.total_slots == plain.total_slots * 3 // 2
    for bad in (["SP-02", 2], {"SP-02": -1}, {"SP-02": 1.5}, {2: 1}):
        with pytest.raises(saqa.SaqaError, match="per_task"):
            saqa.SaqaDataset(db, "val", tasks=tasks, per_task=bad)
    with pytest.raises(saqa.SaqaError, match="does not draw SP-01"):
        saqa.SaqaDataset(db, "val", tasks=tasks, per_task={"SP-01": 2})


def test_balance_targets_equals_the_cli(db, tmp_path, saqa_bin):
    saqa.generate(tmp_path / "py", split="val", db=db, tasks=["SP-02"], images=False, balance_targets="distance")
    run([saqa_bin, "generate", "--split", "val", "--tasks", "SP-02", "--no-images", "--balance-targets", "distance", "--out", tmp_path / "cli"], cwd=ROOT)
    assert (tmp_path / "py/qa.jsonl").read_bytes() == (tmp_path / "cli/qa.jsonl").read_bytes()
    ds = saqa.SaqaDataset(db, "val", tasks=["SP-02"], balance_targets="class", load_points=False)
    assert len(ds) > 0
    with pytest.raises(saqa.SaqaError, match="balance"):
        saqa.SaqaDataset(db, "val", balance_targets="sizes")


def test_draws_past_the_candidates_are_capped_with_a_count_not_padded(db):
    ds = saqa.SaqaDataset(db, split="train", tasks=["SP-02"], per_task={"SP-02": 1000}, load_points=False, image_size=(32, 18))
    assert ds.capped_draws > 0
    assert ds.total_slots + ds.capped_draws == len(db.sample_tokens("train")) * 1000
    ids = [item["id"] for item in ds.get_many(0, range(len(ds)))]
    assert len(set(ids)) * 10 >= len(ids) * 9, f"{len(set(ids))} distinct of {len(ids)}"


def test_generate_epoch_writes_the_loaders_epoch(db, tmp_path):
    tasks = ["SP-01", "SR-02", "SR-03"]
    ds = saqa.SaqaDataset(db, "val", seed=5, tasks=tasks, image_size=(32, 18), load_points=False)
    for epoch in (0, 2):
        saqa.generate(tmp_path / str(epoch), "val", db=db, tasks=tasks, seed=5, epoch=epoch, images=False)
        lines = (tmp_path / str(epoch) / "qa.jsonl").read_text().splitlines()
        records = {r["id"]: r for r in map(json.loads, lines)}
        items = {}
        for i in range(len(ds)):
            if ds.skip_reason(i, epoch=epoch) is None:
                item = ds.get(epoch, i)
                items[item["id"]] = item
        assert sorted(items) == sorted(records), epoch
        for key, item in items.items():
            for field in ("question", "answer", "target"):
                assert item[field] == records[key][field], (epoch, key, field)
    run_json = json.loads((tmp_path / "2" / "saqa-run.json").read_text())
    assert run_json["settings"]["epoch"] == 2


def test_the_old_names_are_deprecated_aliases_of_the_new(db):
    """saqa.NuScenes is saqa.Source, and saqa.torch.SaqaDataset saqa.torch.TorchDataset, for one release:
    the same objects, made with a DeprecationWarning."""
    with pytest.warns(DeprecationWarning, match="saqa.NuScenes is now saqa.Source"):
        old = saqa.NuScenes()
    assert isinstance(old, saqa.Source)
    assert old.sample_tokens() == db.sample_tokens()
    again = pickle.loads(pickle.dumps(old))
    assert again.sample_tokens() == db.sample_tokens()
    a = saqa.SaqaDataset(old, "train", seed=3, load_points=False)
    b = saqa.SaqaDataset(db, "train", seed=3, load_points=False)
    assert a[0]["question"] == b[0]["question"]
    torch = pytest.importorskip("torch")
    st = pytest.importorskip("saqa.torch")
    with pytest.warns(DeprecationWarning, match="saqa.torch.SaqaDataset is now saqa.torch.TorchDataset"):
        t = st.SaqaDataset(db, "train", seed=3, load_points=False)
    assert isinstance(t, st.TorchDataset) and isinstance(t, torch.utils.data.Dataset)
    assert t[0]["question"] == st.TorchDataset(db, "train", seed=3, load_points=False)[0]["question"]
