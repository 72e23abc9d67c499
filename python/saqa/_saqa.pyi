"""The native half of saqa (python/src/lib.rs), private: the public API in
saqa/*.py wraps these names. Every option is keyword-only, and an option
given as None takes the library's default (the Rust configs, as the CLI's).
stubtest checks this file against the built module (python/tests/test_stubs.py)."""

import os
from typing import Any, Callable, Sequence, final

__version__: str

_Path = str | os.PathLike[str]
# A JSONL path, or records in memory: each a JSON text, or (why,) where
# Python could not serialise it.
_Input = _Path | Sequence[str | tuple[str]]

class SaqaError(ValueError): ...

@final
class Source:
    def __new__(
        cls,
        *,
        dataroot: _Path | None = None,
        version: str | None = None,
        openlane: _Path | None = None,
        splits: _Path | None = None,
    ) -> Source: ...
    @property
    def dataroot(self) -> os.PathLike[str]: ...
    @property
    def version(self) -> str: ...
    @property
    def has_lanes(self) -> bool: ...
    def scenes(self, split: str) -> list[str]: ...
    def splits(self) -> list[str]: ...
    def sample_tokens(self) -> list[str]: ...
    def split_samples(self, split: str) -> list[str]: ...
    def inspect(self, sample_token: str) -> dict[str, Any]: ...
    def report(self) -> dict[str, Any]: ...

@final
class Dataset:
    def __new__(
        cls,
        db: Source,
        *,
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
    ) -> Dataset: ...
    def __len__(self) -> int: ...
    def total_slots(self) -> int: ...
    def capped_draws(self) -> int: ...
    def num_samples(self) -> int: ...
    def get(self, epoch: int, index: int) -> dict[str, Any]: ...
    def get_many(
        self, epoch: int, indices: Sequence[int], alloc: Callable[[tuple[int, ...]], Any] | None = None
    ) -> list[dict[str, Any]]: ...
    def skip_reason(self, epoch: int, index: int) -> str | None: ...

def eval_grounding(predictions: _Input, *, bench: _Input | None = None) -> dict[str, Any]: ...
def eval_planning(predictions: _Input, gt: _Input, *, protocol: str | None = None) -> dict[str, Any]: ...
def eval_language(predictions: _Input, *, pretokenized: bool = False) -> dict[str, Any]: ...
def eval_qa(predictions: _Input, *, qa: _Input | None = None) -> dict[str, Any]: ...
def bench_grounding(db: Source, *, split: str | None = None, seed: int | None = None) -> list[dict[str, Any]]: ...
def bench_baseline(
    db: Source,
    *,
    split: str | None = None,
    qa: _Input | None = None,
    grounding: _Input | None = None,
    seed: int | None = None,
    lidar: bool = False,
) -> dict[str, Any]: ...
def bench_planning(
    db: Source,
    *,
    split: str | None = None,
    protocol: str | None = None,
    map: bool = False,
    map_dir: _Path | None = None,
) -> list[dict[str, Any]]: ...
def generate(
    out: _Path,
    db: Source,
    *,
    split: str | None = None,
    tasks: Sequence[str] | None = None,
    seed: int | None = None,
    epoch: int | None = None,
    shard: tuple[int, int] | None = None,
    format: str | None = None,
    images: bool = True,
    per_sample: int | None = None,
    force: bool = False,
    image_root: str | None = None,
    allow_unresolved: bool = False,
    blind: bool = False,
    sp01_yes: float | None = None,
    per_task: dict[str, int] | None = None,
    balance_targets: str | None = None,
    sp01_drivable: str | None = None,
    shard_size: int | str | None = None,
) -> dict[str, Any]: ...
def export(
    qa: _Path,
    format: str,
    out: _Path,
    *,
    dataroot: _Path | None = None,
    image_root: str | None = None,
    force: bool = False,
    allow_unresolved: bool = False,
    shard_size: int | str | None = None,
    version: str | None = None,
) -> dict[str, Any]: ...
def combine(parts: Sequence[_Path], out: _Path, *, force: bool = False) -> dict[str, Any]: ...
def sample_key(id: str) -> str: ...
def sample_id(key: str) -> str | None: ...
def gallery(
    qa: _Path, out: _Path, db: Source, *, per_task: int | None = None, seed: int | None = None, force: bool = False
) -> dict[str, Any]: ...
