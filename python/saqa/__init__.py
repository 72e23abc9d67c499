"""saqa from Python: the same Rust code as the `saqa` CLI.

    import saqa
    db = saqa.Source()                        # the bundled example data
    ds = saqa.SaqaDataset(db, split="train", seed=0)
    item = ds[0]                              # dict: question, answer, images, points, ...
    saqa.generate("saqa-out", split="train")  # the same files as `saqa generate`
    saqa.eval.grounding("preds.jsonl", bench="bench.jsonl")

Errors are `saqa.SaqaError` (a `ValueError`) with the CLI's message.
"""

from __future__ import annotations

import numbers
import operator
import os
import warnings
from typing import Any, Iterable, Sequence

from . import _saqa
from ._saqa import SaqaError

__all__ = ["Source", "NuScenes", "SaqaDataset", "SaqaError", "generate", "export", "combine", "sample_key", "sample_id", "gallery", "bench", "eval", "__version__"]
__version__ = _saqa.__version__


def _path(p: Any) -> str | None:
    return None if p is None else os.fspath(p)


# Argument conversion: Python values to the native types, refused with the
# argument's name where they are not what the library takes (the checks of
# the values themselves are the library's).


# The largest whole number the library takes (its counts are 64-bit).
_MAX_WHOLE = 2**64 - 1


def _whole(name: str, value: Any) -> int:
    """A whole number >= 0 (an int or numpy integer, not a bool, float or str)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise SaqaError(f"{name} {value!r}: expected a whole number >= 0, not {type(value).__name__}")
    n = int(value)
    if n < 0:
        raise SaqaError(f"{name} {n}: expected a whole number >= 0")
    if n > _MAX_WHOLE:
        raise SaqaError(f"{name} {n}: over the largest whole number saqa takes (2**64 - 1)")
    return n


def _whole_or_none(name: str, value: Any) -> int | None:
    """None (the library's default) or a whole number >= 0."""
    return None if value is None else _whole(name, value)


def _index(index: Any, n: int) -> int:
    """Item `index` of `n` as Python sequences take it (from the end when
    negative), or an IndexError; an int or numpy integer, never a str or float."""
    i = operator.index(index)
    if i < 0:
        i += n
    if not 0 <= i < n:
        raise IndexError(f"index {index} out of range for {n} items")
    return i


def _flag(name: str, value: Any) -> bool:
    """True or False (a bool or numpy bool), never another value made one:
    `blind="false"` would be a blind run."""
    if isinstance(value, bool):
        return value
    if type(value).__module__ == "numpy" and type(value).__name__ in ("bool", "bool_"):
        return bool(value)
    raise SaqaError(f"{name} {value!r}: expected True or False, not {type(value).__name__}")


def _name(name: str, value: Any) -> str | None:
    """None (the library's default) or a setting's name, such as "distance"."""
    if value is None or isinstance(value, str):
        return value
    raise SaqaError(f"{name} {value!r}: expected a setting's name (a str) or None, not {type(value).__name__}")


def _byte_count(name: str, value: Any) -> int | str | None:
    """None, a whole number of bytes, or a size string such as "1G" (parsed by the library)."""
    if value is None or isinstance(value, str):
        return value
    return _whole(name, value)


def _fraction(name: str, value: Any) -> float | None:
    """None, or a real number (not a bool or str); its range is checked by the library."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise SaqaError(f"{name} {value!r}: expected a number from 0 to 1, not {type(value).__name__}")
    return float(value)


def _per_task(value: Any) -> dict[str, int] | None:
    """None, or {task code: whole number of draws}."""
    if value is None:
        return None
    if not isinstance(value, dict):
        raise SaqaError(f"per_task {value!r}: expected a dict such as {{'SP-02': 3}}, not {type(value).__name__}")
    out = {}
    for k, v in value.items():
        if not isinstance(k, str):
            raise SaqaError(f"per_task key {k!r}: expected a task code such as 'SP-02'")
        out[k] = _whole(f"per_task {k}", v)
    return out


def _pair(name: str, value: Any, first: str, second: str) -> tuple[int, int]:
    """Exactly two whole numbers, such as (width, height)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Sequence) or len(value) != 2:
        raise SaqaError(f"{name} {value!r}: expected ({first}, {second}), two whole numbers")
    return (_whole(f"{name} {first}", value[0]), _whole(f"{name} {second}", value[1]))


def _size(value: Any) -> tuple[int, int] | None:
    """`image_size`: None or (width, height)."""
    return None if value is None else _pair("image_size", value, "width", "height")


def _tasks(value: Any) -> list[str] | None:
    """`tasks`: None or a list of task codes (a single string is refused, not split into letters)."""
    if value is None:
        return None
    if isinstance(value, (str, bytes)):
        raise SaqaError(f"tasks {value!r}: expected a list of task codes such as ['SP-01', 'SR-02'], not a string")
    out = list(value)
    for t in out:
        if not isinstance(t, str):
            raise SaqaError(f"tasks: {t!r} is not a task code (a string such as 'SP-01')")
    return out


def _db(value: Any) -> "Source":
    if not isinstance(value, Source):
        raise TypeError(f"db must be a saqa.Source, not {type(value).__name__}")
    return value


class Source:
    """An opened dataset (Rust's `saqa::source::Source`): nuScenes tables,
    OpenLane-V2 lanes and splits.

    Every argument None means the bundled example data with its lanes and
    splits. `version` None: the only table folder (or the one `v1.0-*`).
    `splits` None: DATAROOT/splits.json, else the OpenLane-V2 index's.
    Pickles by its arguments (a DataLoader worker reopens it).
    """

    def __init__(self, dataroot=None, version=None, openlane=None, splits=None):
        self._open(dict(dataroot=_path(dataroot), version=version, openlane=_path(openlane), splits=_path(splits)))

    def _open(self, kwargs: dict[str, Any]) -> None:
        self._kwargs = kwargs
        self._native = _saqa.Source(**kwargs)

    def __getstate__(self):
        return {"kwargs": self._kwargs}

    def __setstate__(self, state):
        self._open(state["kwargs"])

    def __repr__(self):
        return f"saqa.Source(dataroot={str(self.dataroot)!r}, version={self.version!r})"

    @property
    def dataroot(self) -> str:
        return os.fspath(self._native.dataroot)

    @property
    def version(self) -> str:
        return self._native.version

    @property
    def has_lanes(self) -> bool:
        return self._native.has_lanes

    def scenes(self, split: str) -> list[str]:
        """The scene names of a split."""
        return self._native.scenes(split)

    def splits(self) -> list[str]:
        """The split names."""
        return self._native.splits()

    def sample_tokens(self, split: str | None = None) -> list[str]:
        """Sample tokens by scene name then time (of one split, or all)."""
        if split is None:
            return self._native.sample_tokens()
        return self._native.split_samples(split)

    def inspect(self, sample_token: str) -> dict:
        """The `saqa inspect` JSON of a sample, as a dict."""
        return self._native.inspect(sample_token)

    def report(self) -> dict:
        """What loading found: record counts, dangling links, the cache."""
        return self._native.report()


class NuScenes(Source):
    """Deprecated: `saqa.Source`, under the name it had before it took the
    Rust type's. Kept for one release; making one warns."""

    def __init__(self, dataroot=None, version=None, openlane=None, splits=None):
        warnings.warn("saqa.NuScenes is now saqa.Source (same arguments); the old name goes in the next release", DeprecationWarning, stacklevel=2)
        super().__init__(dataroot=dataroot, version=version, openlane=openlane, splits=splits)


class SaqaDataset:
    """The on-the-fly SA-QA loader over a split, map-style.

    Item i of epoch e is a pure function of (seed, e, i, rank, world_size),
    exactly as the Rust loader's `SaqaDataset::item`. Every index yields an
    item: a slot whose pair cannot be made (no lanes, no candidate, no arrow
    fits) is served by the next makeable slot of the same rank, so an epoch's
    items are the makeable pairs, a few served twice; draws past a sample's
    distinct choices are no slots (see `capped_draws`). `image_size=(w, h)`
    resizes the images for a VLM (reduced-scale JPEG decode, then resize);
    prompts are laid out at full size and drawn scaled. `blind=True` blanks
    the sensors (grey images with the prompts still drawn, no points: an
    empty array when `load_points`), the items otherwise the same: a model's
    score on them is what it gets from the text alone. `sp01_yes=p` sets the
    wanted fraction of SP-01's Yes answers (as `saqa generate --sp01-yes`);
    `per_task={"SP-02": 3}` draws those tasks that many times a sample instead
    of `per_sample` (as `--per-sample SP-02=3`), the epoch's mix.
    `sp01_drivable="lane-segments"` takes SP-01's drivable area from the
    lane segments' lane lines (as `--sp01-drivable`). `balance_targets`
    ("candidates", "distance" or "class", as `--balance-targets`) is what the
    object tasks draw their target uniformly over. Every option left None
    (`split`, `seed`, `per_sample` and these two among them) takes the
    library's default, the one the CLI shows in `saqa generate --help`.
    """

    def __init__(
        self,
        db: Source,
        split: str | None = None,
        seed: int | None = None,
        tasks: Sequence[str] | None = None,
        per_sample: int | None = None,
        image_size: tuple[int, int] | None = None,
        rank: int | None = None,
        world_size: int | None = None,
        load_points: bool = True,
        blind: bool = False,
        sp01_yes: float | None = None,
        per_task: dict[str, int] | None = None,
        balance_targets: str | None = None,
        sp01_drivable: str | None = None,
    ):
        self._db = _db(db)
        self._kwargs: dict[str, Any] = dict(
            split=_name("split", split),
            seed=_whole_or_none("seed", seed),
            tasks=_tasks(tasks),
            per_sample=_whole_or_none("per_sample", per_sample),
            image_size=_size(image_size),
            rank=_whole_or_none("rank", rank),
            world_size=_whole_or_none("world_size", world_size),
            load_points=_flag("load_points", load_points),
            blind=_flag("blind", blind),
            sp01_yes=_fraction("sp01_yes", sp01_yes),
            per_task=_per_task(per_task),
            balance_targets=_name("balance_targets", balance_targets),
            sp01_drivable=_name("sp01_drivable", sp01_drivable),
        )
        self._native = _saqa.Dataset(db._native, **self._kwargs)
        self.epoch = 0

    def __getstate__(self):
        return {"db": self._db, "kwargs": self._kwargs, "epoch": self.epoch}

    def __setstate__(self, state):
        self.__init__(state["db"], **state["kwargs"])
        self.epoch = state["epoch"]

    def __len__(self) -> int:
        return len(self._native)

    @property
    def total_slots(self) -> int:
        """Slots of one epoch over all ranks (samples x tasks x per_sample, less `capped_draws`)."""
        return self._native.total_slots()

    @property
    def capped_draws(self) -> int:
        """Draws asked for that no slot holds, because their sample has fewer distinct
        choices of the task (SP-02, SR-01, SR-02, SR-04 with more than one draw per
        sample): the epoch is that much shorter instead of padded with repeats."""
        return self._native.capped_draws()

    def set_epoch(self, epoch: int) -> None:
        """Items of `ds[i]` come from this epoch from now on."""
        self.epoch = _whole("epoch", epoch)

    def _index(self, index: int) -> int:
        return _index(index, len(self))

    def get(self, epoch: int, index: int) -> dict:
        """Item `index` of `epoch`."""
        return self._native.get(_whole("epoch", epoch), self._index(index))

    def __getitem__(self, index: int) -> dict:
        return self.get(self.epoch, index)

    def get_many(self, epoch: int, indices: Iterable[int], alloc=None) -> list[dict]:
        """Items `indices` of `epoch` in one native call (made in parallel).

        When every image has one size, the batch is decoded into one
        (B, cameras, H, W, 3) uint8 array and each item's images are views of
        it: a recycled native buffer, or `alloc(shape)`'s writable array when
        given (saqa.torch passes a shared-memory tensor's in DataLoader workers)."""
        return self._native.get_many(_whole("epoch", epoch), [self._index(i) for i in indices], alloc)

    def __getitems__(self, indices: Iterable[int]) -> list[dict]:
        return self.get_many(self.epoch, indices)

    def skip_reason(self, index: int, epoch: int | None = None) -> str | None:
        """Why slot `index` cannot be made (it is then served by another), or None."""
        e = self.epoch if epoch is None else _whole("epoch", epoch)
        return self._native.skip_reason(e, self._index(index))


def generate(
    out,
    split: str | None = None,
    db: Source | None = None,
    dataroot=None,
    version=None,
    openlane=None,
    splits=None,
    tasks: Sequence[str] | None = None,
    seed: int | None = None,
    epoch: int | None = None,
    shard: tuple[int, int] | None = None,
    format: str | None = None,
    images: bool = True,
    per_sample: int | None = None,
    force: bool = False,
    image_root=None,
    allow_unresolved: bool = False,
    blind: bool = False,
    sp01_yes: float | None = None,
    per_task: dict[str, int] | None = None,
    balance_targets: str | None = None,
    sp01_drivable: str | None = None,
    shard_size: int | str | None = None,
) -> dict:
    """`saqa generate`: writes the same files as the CLI; returns summary.json's dict.

    `format`: "jsonl", "llava", "sharegpt" (LLaMA-Factory), "internvl" or "qwen"; or the
    shard formats "webdataset" and "parquet", whose shards hold the images (at most
    `shard_size` each: a byte count or a string such as "1G"; None: 1G).
    `image_root`: None (trainer image paths relative to `out`; llava keeps qa.jsonl's own
    paths), "absolute", or a folder. `epoch`: write the pairs the loader (`SaqaDataset`) hands
    out in that epoch for the same seed and options (0: the seed's own draws). An option
    left None takes the library's default, as `saqa generate` does."""
    if db is None:
        db = Source(dataroot=dataroot, version=version, openlane=openlane, splits=splits)
    # By keyword: the native function takes its options by name only.
    return _saqa.generate(
        os.fspath(out),
        _db(db)._native,
        split=_name("split", split),
        tasks=_tasks(tasks),
        seed=_whole_or_none("seed", seed),
        epoch=_whole_or_none("epoch", epoch),
        shard=None if shard is None else _pair("shard", shard, "k", "n"),
        format=_name("format", format),
        images=_flag("images", images),
        per_sample=_whole_or_none("per_sample", per_sample),
        force=_flag("force", force),
        image_root=None if image_root is None else os.fspath(image_root),
        allow_unresolved=_flag("allow_unresolved", allow_unresolved),
        blind=_flag("blind", blind),
        sp01_yes=_fraction("sp01_yes", sp01_yes),
        per_task=_per_task(per_task),
        balance_targets=_name("balance_targets", balance_targets),
        sp01_drivable=_name("sp01_drivable", sp01_drivable),
        shard_size=_byte_count("shard_size", shard_size),
    )


from . import bench, eval  # noqa: E402  (they use the names above)


def export(
    qa,
    format: str,
    out,
    dataroot=None,
    image_root=None,
    force: bool = False,
    allow_unresolved: bool = False,
    shard_size: int | str | None = None,
    version: str | None = None,
) -> dict:
    """`saqa export`: the run `qa` (a qa.jsonl) in a trainer's layout ("llava",
    "sharegpt", "internvl" or "qwen"), or packed with its images into shards
    ("webdataset", "parquet"; at most `shard_size` each, None: 1G), in the folder
    `out`; `dataroot` is the dataroot the run read (None: the bundled example
    data), `version` its table folder (None: the only one there; the shard
    formats read the cameras' sizes from it). Image paths that do not resolve
    to their file from the image root are an error unless `allow_unresolved`.
    Returns {"records": n, "files": [...], "unresolved": n, "notes": [...]} (notes: what a
    shard export could not carry over from the run, and why)."""
    return _saqa.export(
        os.fspath(qa),
        str(format),
        os.fspath(out),
        dataroot=_path(dataroot),
        image_root=None if image_root is None else os.fspath(image_root),
        force=_flag("force", force),
        allow_unresolved=_flag("allow_unresolved", allow_unresolved),
        shard_size=_byte_count("shard_size", shard_size),
        version=None if version is None else str(version),
    )


def combine(parts: Sequence[Any], out, force: bool = False) -> dict:
    """`saqa combine`: the outputs of one run's scene shards (`generate(...,
    shard=(k, n))` for k = 0 .. n-1, given in that order) made into the run's
    output in the folder `out`: qa.jsonl concatenated (the unsharded run's
    bytes), summary.json added up, the images or shards hard-linked (copied
    across file systems) with one saqa-index.json. Returns {"parts",
    "records", "format", "files", "copied", "summary"}."""
    if isinstance(parts, (str, bytes, os.PathLike)):
        raise SaqaError("parts: expected a list of the parts' folders, not one path")
    return _saqa.combine([os.fspath(p) for p in parts], os.fspath(out), force=_flag("force", force))


def sample_key(id: str) -> str:
    """A record's id as its WebDataset sample's key (`__key__`): letters,
    digits, "-" and "_" kept, every other byte as %XX."""
    return _saqa.sample_key(str(id))


def sample_id(key: str) -> str | None:
    """The record id a WebDataset sample's key was made from; None for a key no id gives."""
    return _saqa.sample_id(str(key))


def gallery(qa, out, db: Source | None = None, per_task: int | None = None, seed: int | None = None, force: bool = False) -> dict:
    """`saqa gallery`: a static HTML page of the run `qa` in the folder `out`
    (`db`: the dataset the run read; None: the bundled example data). Returns
    {"pairs", "per_task", "pictures"}."""
    if db is None:
        db = Source()
    return _saqa.gallery(
        os.fspath(qa),
        os.fspath(out),
        _db(db)._native,
        per_task=_whole_or_none("per_task", per_task),
        seed=_whole_or_none("seed", seed),
        force=_flag("force", force),
    )
