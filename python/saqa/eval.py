"""Evaluators: each argument is a JSONL path or a list of dicts in memory;
the result has exactly the keys and numbers of the CLI's `--json`.
Records given in memory are numbered from 1 in problems, as lines would be."""

from __future__ import annotations

import json
import os

from . import _flag, _name, _saqa
from ._saqa import SaqaError


def _plain(o):
    """numpy scalars and arrays as the numbers and lists they hold."""
    item, tolist = getattr(o, "item", None), getattr(o, "tolist", None)
    if callable(tolist) and hasattr(o, "shape") and o.shape != ():
        return tolist()
    if callable(item):
        return item()
    raise TypeError(f"Object of type {type(o).__name__} is not JSON serializable")


def _record(record) -> str | tuple[str]:
    """A record's JSON text, or (why it has none,): that record alone is then
    a problem at its position, as a line of a file that is not JSON would be."""
    try:
        return json.dumps(record, allow_nan=False, default=_plain)
    except (TypeError, ValueError, RecursionError) as e:
        return (f"not JSON-serialisable ({e})",)


def _input(x, name: str):
    if x is None:
        return None
    if isinstance(x, (list, tuple)):
        return [_record(r) for r in x]
    return os.fspath(x)


def grounding(predictions, bench=None) -> dict:
    """`saqa eval grounding`: BEV mIoU per distance group, class accuracy."""
    return _saqa.eval_grounding(_input(predictions, "predictions"), bench=_input(bench, "bench"))


def planning(predictions, gt, protocol: str | None = None) -> dict:
    """`saqa eval planning`: L2, collision and intersection rates at 1/2/3 s."""
    return _saqa.eval_planning(_input(predictions, "predictions"), _input(gt, "gt"), protocol=_name("protocol", protocol))


def language(predictions, pretokenized: bool = False) -> dict:
    """`saqa eval language`: BLEU-1..4, ROUGE-L, CIDEr (pycocoevalcap's numbers)."""
    return _saqa.eval_language(_input(predictions, "predictions"), pretokenized=_flag("pretokenized", pretokenized))


def qa(predictions, qa=None) -> dict:
    """`saqa eval qa`: a score for every SA-QA task."""
    return _saqa.eval_qa(_input(predictions, "predictions"), qa=_input(qa, "qa"))
