"""Benchmarks as lists of dicts (the records `saqa bench` writes)."""

from __future__ import annotations

import os

from . import _saqa, _db, _flag, _name, _whole_or_none
from ._saqa import SaqaError


def grounding(db, split: str | None = None, seed: int | None = None) -> list[dict]:
    """`saqa bench grounding`: one object per distance group per frame."""
    return _saqa.bench_grounding(_db(db)._native, split=_name("split", split), seed=_whole_or_none("seed", seed))


def baseline(
    db, split: str | None = None, qa=None, grounding=None, seed: int | None = None, lidar: bool = False
) -> dict:
    """`saqa bench baseline`: the sensor-blind answers to the records of a generated
    qa.jsonl (`qa`) or a grounding benchmark (`grounding`), each a path or a list of
    dicts, from `split`'s statistics. Returns `{"predictions": [{"id", "prediction"}, ...],
    "problems": [...], "warnings": [...]}`: a prediction for every record (the empty one,
    scored as unparsed, where the statistics have nothing to answer from, with the reason in
    `problems`), and a warning when the records are of `split`'s own samples; score the
    predictions with `saqa.eval.qa` / `saqa.eval.grounding` beside a model's. A file that
    holds no record of the kind given is refused. `lidar=True` answers the grounding
    records from the LIDAR_TOP sweep (`saqa bench baseline --lidar`; "lidar_fallbacks"
    counts the boxes without a point, answered blind). Given a file with a manifest (a
    benchmark from `saqa bench`, or a `qa.jsonl` with its run record), the file is checked
    against it and every prediction carries its id under "benchmark"."""
    from .eval import _input

    return _saqa.bench_baseline(
        _db(db)._native,
        split=_name("split", split),
        qa=None if qa is None else _input(qa, "qa"),
        grounding=None if grounding is None else _input(grounding, "grounding"),
        seed=_whole_or_none("seed", seed),
        lidar=_flag("lidar", lidar),
    )


def planning(
    db, split: str | None = None, protocol: str | None = None, map: bool | None = None, map_dir=None
) -> list[dict]:
    """`saqa bench planning`: GT trajectories, obstacles and (with `map`) the drivable area,
    read from DATAROOT/maps, or from `map_dir` (which implies `map`, as `--map-dir` does)."""
    if map is False and map_dir is not None:
        raise SaqaError("map_dir is given but map=False: the map would be read from map_dir; drop one of them")
    return _saqa.bench_planning(
        _db(db)._native,
        split=_name("split", split),
        protocol=_name("protocol", protocol),
        map=(map is not None and _flag("map", map)) or map_dir is not None,
        map_dir=None if map_dir is None else os.fspath(map_dir),
    )
