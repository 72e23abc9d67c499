"""The same bad input fails with the same message in every front end: the
`saqa` command and the Python package take their checks and their words from
the library. Each case gives the CLI arguments (where the CLI takes the
input) and the Python call; the Python message must appear whole in the
CLI's error output. Loader settings, which only Python and Rust take, must
give the Rust loader's exact words (tests/loader.rs checks the same strings)."""

import json
import pathlib
import shutil

import pytest

import saqa

from conftest import ROOT, run

FIXTURES = ROOT / "fixtures"


def python_error(call) -> str:
    with pytest.raises(saqa.SaqaError) as e:
        call()
    return str(e.value)


def cli_error(saqa_bin, args, cwd) -> str:
    code, out, err = run([saqa_bin, *args], cwd=cwd, check=False)
    assert code != 0, f"saqa {' '.join(map(str, args))} succeeded:\n{out}"
    return err


@pytest.fixture(scope="module")
def planning_gt(tmp_path_factory, saqa_bin):
    d = tmp_path_factory.mktemp("planning")
    gt = d / "planning_gt.jsonl"
    run([saqa_bin, "bench", "planning", "--split", "val", "--out", gt])
    preds = d / "preds.jsonl"
    with open(gt) as f, open(preds, "w") as p:
        for line in f:
            g = json.loads(line)
            p.write(json.dumps({"sample_token": g["sample_token"], "trajectory": g["gt_trajectory"]}) + "\n")
    return gt, preds


@pytest.fixture(scope="module")
def sweep_folder_root(tmp_path_factory):
    """A copy of the example data whose LIDAR_TOP sweeps are folders."""
    root = tmp_path_factory.mktemp("sweep") / "nuscenes"
    shutil.copytree(FIXTURES / "nuscenes", root, ignore=shutil.ignore_patterns(".saqa-cache"))
    for sweep in (root / "samples" / "LIDAR_TOP").iterdir():
        sweep.unlink()
        sweep.mkdir()
    token = saqa.Source(dataroot=root).sample_tokens()[0]
    return root, token


# (name, CLI arguments, Python call): both refuse the input.
GENERATE_CASES = [
    ("unknown task", ["--tasks", "SP-09"], dict(tasks=["SP-09"])),
    ("unknown task, lower case", ["--tasks", "sp01,xx"], dict(tasks=["sp01", "xx"])),
    ("task listed twice", ["--tasks", "SP-01,SP-01"], dict(tasks=["SP-01", "SP-01"])),
    ("task listed twice, two spellings", ["--tasks", "SR-02,sr02"], dict(tasks=["SR-02", "sr02"])),
    ("no draws", ["--per-sample", "0"], dict(per_sample=0)),
    ("too many draws", ["--per-sample", "1001"], dict(per_sample=1001)),
    ("scene shard past its count", ["--shard", "3/2"], dict(shard=(3, 2))),
    ("scene shard of zero", ["--shard", "0/0"], dict(shard=(0, 0))),
    ("unknown split", ["--split", "nope"], dict(split="nope")),
]


@pytest.mark.parametrize("name,args,kwargs", GENERATE_CASES, ids=[c[0] for c in GENERATE_CASES])
def test_generate_refuses_alike(name, args, kwargs, saqa_bin, tmp_path, db):
    kwargs = {"split": "train", **kwargs}
    cli_args = list(args) if "--split" in args else ["--split", "train", *args]
    message = python_error(lambda: saqa.generate(tmp_path / "py-out", db=db, **kwargs))
    err = cli_error(saqa_bin, ["generate", *cli_args, "--out", tmp_path / "cli-out"], tmp_path)
    assert message in err, f"{name}: Python said {message!r}, the CLI:\n{err}"
    # Nothing was written by either.
    assert not (tmp_path / "py-out").exists() and not (tmp_path / "cli-out").exists()


def test_planning_protocol_mismatch_alike(planning_gt, saqa_bin, tmp_path):
    gt, preds = planning_gt
    message = python_error(lambda: saqa.eval.planning(str(preds), str(gt), protocol="bevplanner"))
    assert "holds omnidrive GT records but the protocol asked for is bevplanner" in message
    err = cli_error(saqa_bin, ["eval", "planning", preds, "--gt", gt, "--protocol", "bevplanner"], tmp_path)
    assert message in err, err


def test_a_folder_where_the_sweep_should_be_alike(sweep_folder_root, saqa_bin, tmp_path):
    root, token = sweep_folder_root
    message = python_error(lambda: saqa.Source(dataroot=root).inspect(token))
    assert message.startswith(str(root / "samples" / "LIDAR_TOP")), message
    assert message.endswith(": is a folder, not a file"), message
    err = cli_error(saqa_bin, ["inspect", "--dataroot", root, "--sample", token], tmp_path)
    assert message in err, err


def test_unknown_sample_alike(db, saqa_bin, tmp_path):
    message = python_error(lambda: db.inspect("nosuchsample"))
    err = cli_error(saqa_bin, ["inspect", "--sample", "nosuchsample"], tmp_path)
    assert message in err, err


def test_missing_splits_file_alike(saqa_bin, tmp_path):
    root = tmp_path / "nuscenes"
    shutil.copytree(FIXTURES / "nuscenes", root, ignore=shutil.ignore_patterns(".saqa-cache"))
    (root / "splits.json").unlink()
    message = python_error(lambda: saqa.Source(dataroot=root).scenes("train"))
    err = cli_error(saqa_bin, ["bench", "grounding", "--dataroot", root, "--out", tmp_path / "b.jsonl"], tmp_path)
    assert message in err, err


# Loader settings: (name, keyword arguments, the Rust loader's words).
LOADER_CASES = [
    ("world of zero", dict(rank=0, world_size=0), "rank 0 of world size 0: need 0 <= rank < world_size"),
    ("rank past the world", dict(rank=2, world_size=2), "rank 2 of world size 2: need 0 <= rank < world_size"),
    ("zero image width", dict(image_size=(0, 252)), "image_size (0, 252): each side must be 1 to 4096 pixels"),
    ("huge image", dict(image_size=(20000, 20000)), "image_size (20000, 20000): each side must be 1 to 4096 pixels"),
    ("no draws", dict(per_sample=0), "per_sample 0: expected 1 to 1000"),
    ("task listed twice", dict(tasks=["SP-02", "SP-02"]), "task SP-02 is listed twice"),
    ("unknown task", dict(tasks=["SP-9"]), 'unknown task "SP-9": expected one of SP-01, SP-02'),
    ("no tasks", dict(tasks=[]), "no tasks given"),
]


@pytest.mark.parametrize("name,kwargs,words", LOADER_CASES, ids=[c[0] for c in LOADER_CASES])
def test_loader_settings_refused_with_the_libraries_words(name, kwargs, words, db):
    message = python_error(lambda: saqa.SaqaDataset(db, split="train", **kwargs))
    assert message.startswith(words), f"{name}: {message!r}"


def test_loader_and_generate_share_the_task_rule(db, saqa_bin, tmp_path):
    message = python_error(lambda: saqa.SaqaDataset(db, split="train", tasks=["SP-01", "SP-01"]))
    err = cli_error(saqa_bin, ["generate", "--split", "train", "--tasks", "SP-01,SP-01", "--out", tmp_path / "o"], tmp_path)
    assert message in err, err


@pytest.mark.parametrize("version", ["../nuscenes/v1.0-mini", "/tmp/v1.0-mini", "..", "v1.0-mini/"])
def test_a_version_that_is_a_path_alike(version, saqa_bin, tmp_path):
    """A version names a folder inside the dataroot: a path would read the
    tables, and write their cache, outside it."""
    message = python_error(lambda: saqa.Source(version=version))
    assert f"version {json.dumps(version)}: give the name of a version folder" in message, message
    err = cli_error(saqa_bin, ["inspect", "--version", version], tmp_path)
    assert message in err, err


# Flags and counts of the Python front end: a value of another type is
# refused with the argument's name, never made a bool or cut to 64 bits.
FLAG_CASES = [
    ("blind as text", lambda db, out: saqa.generate(out, db=db, blind="false"), "blind 'false': expected True or False"),
    ("images as text", lambda db, out: saqa.generate(out, db=db, images="no"), "images 'no': expected True or False"),
    ("force as a number", lambda db, out: saqa.generate(out, db=db, force=1), "force 1: expected True or False"),
    ("loader blind as text", lambda db, out: saqa.SaqaDataset(db, blind="no"), "blind 'no': expected True or False"),
    ("load_points as None", lambda db, out: saqa.SaqaDataset(db, load_points=None), "load_points None"),
    ("shard size past 64 bits", lambda db, out: saqa.generate(out, db=db, format="webdataset", shard_size=2**64), "shard_size 18446744073709551616: over the largest"),
    ("draws past 64 bits", lambda db, out: saqa.generate(out, db=db, per_task={"SP-02": 2**70}), "per_task SP-02 1180591620717411303424: over the largest"),
]


@pytest.mark.parametrize("name,call,words", FLAG_CASES, ids=[c[0] for c in FLAG_CASES])
def test_flags_and_counts_are_never_coerced(name, call, words, db, tmp_path):
    message = python_error(lambda: call(db, tmp_path / "o"))
    assert words in message, f"{name}: {message!r}"
    assert not (tmp_path / "o").exists()


def test_a_shard_size_without_a_shard_format_is_refused_alike(db, saqa_bin, tmp_path):
    message = python_error(lambda: saqa.generate(tmp_path / "o", db=db, shard_size="1G"))
    err = cli_error(saqa_bin, ["generate", "--split", "train", "--shard-size", "1G", "--out", tmp_path / "o"], tmp_path)
    assert "writes no shard files" in message and message in err, err
    assert not (tmp_path / "o").exists()


def test_sp01_yes_without_sp01_is_refused_alike(db, saqa_bin, tmp_path):
    message = python_error(lambda: saqa.generate(tmp_path / "o", db=db, tasks=["SP-02"], sp01_yes=0.5))
    err = cli_error(saqa_bin, ["generate", "--tasks", "SP-02", "--sp01-yes", "0.5", "--out", tmp_path / "o"], tmp_path)
    assert "SP-01 is not among the tasks" in message and message in err, err
    loader = python_error(lambda: saqa.SaqaDataset(db, tasks=["SP-02"], sp01_yes=0.5))
    assert loader == message


def test_a_dataroot_without_splits_falls_back_to_the_openlane_index_alike(saqa_bin, tmp_path):
    root = tmp_path / "nuscenes"
    shutil.copytree(FIXTURES / "nuscenes", root, ignore=shutil.ignore_patterns(".saqa-cache"))
    (root / "splits.json").unlink()
    lanes = FIXTURES / "openlane"
    db = saqa.Source(dataroot=root, openlane=lanes)
    want = saqa.bench.grounding(db, "val")
    assert want, "the OpenLane-V2 index's val split has records"
    out = tmp_path / "b.jsonl"
    run([saqa_bin, "bench", "grounding", "--dataroot", root, "--openlane", lanes, "--split", "val", "--out", out], cwd=tmp_path)
    assert [json.loads(line) for line in out.read_text().splitlines()] == want


def test_native_options_are_taken_by_name_only(db, tmp_path):
    """A native option passed by position is refused, so the wrapper's keywords are the
    only way in: an option renamed or moved in the binding fails loudly, never shifts."""
    from saqa import _saqa

    with pytest.raises(TypeError):
        _saqa.generate(str(tmp_path / "o"), db._native, "train")
    with pytest.raises(TypeError):
        _saqa.export("qa.jsonl", "qwen", str(tmp_path / "o"), None)
    with pytest.raises(TypeError):
        _saqa.combine(["a"], str(tmp_path / "o"), False)
    with pytest.raises(TypeError):
        _saqa.bench_baseline(db._native, "train", None)
    with pytest.raises(TypeError):
        _saqa.Source(None)
    with pytest.raises(TypeError):
        _saqa.Dataset(db._native, "train")
    with pytest.raises(TypeError):
        _saqa.bench_grounding(db._native, "val")
    with pytest.raises(TypeError):
        _saqa.bench_planning(db._native, "val")
    for f in (_saqa.eval_grounding, _saqa.eval_language, _saqa.eval_qa):
        with pytest.raises(TypeError):
            f("predictions.jsonl", None)
    with pytest.raises(TypeError):
        _saqa.eval_planning("predictions.jsonl", "gt.jsonl", "omnidrive")
    assert not (tmp_path / "o").exists()
