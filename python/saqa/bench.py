"""Benchmarks as lists of dicts (the records `saqa bench` writes)."""

from __future__ import annotations

import os

from . import _saqa


def grounding(db, split: str = "val", seed: int = 0) -> list[dict]:
    """`saqa bench grounding`: one object per distance group per frame."""
    return _saqa.bench_grounding(db._native, split, seed)


def planning(db, split: str = "val", protocol: str = "omnidrive", map: bool = False, map_dir=None) -> list[dict]:
    """`saqa bench planning`: GT trajectories, obstacles and (with `map`) the drivable area."""
    return _saqa.bench_planning(db._native, split, protocol, map, None if map_dir is None else os.fspath(map_dir))
