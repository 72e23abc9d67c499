"""Evaluators: each argument is a JSONL path or a list of dicts in memory;
the result has exactly the keys and numbers of the CLI's `--json`.
Records given in memory are numbered from 1 in problems, as lines would be."""

from __future__ import annotations

import json
import os

from . import _saqa
from ._saqa import SaqaError


def _input(x, name: str):
    if x is None:
        return None
    if isinstance(x, (list, tuple)):
        out = []
        for i, record in enumerate(x):
            try:
                out.append(json.dumps(record, allow_nan=False))
            except (TypeError, ValueError) as e:
                raise SaqaError(f"{name}[{i}]: not JSON-serialisable ({e})") from None
        return out
    return os.fspath(x)


def grounding(predictions, bench=None) -> dict:
    """`saqa eval grounding`: BEV mIoU per distance group, class accuracy."""
    return _saqa.eval_grounding(_input(predictions, "predictions"), _input(bench, "bench"))


def planning(predictions, gt, protocol: str = "omnidrive") -> dict:
    """`saqa eval planning`: L2, collision and intersection rates at 1/2/3 s."""
    return _saqa.eval_planning(_input(predictions, "predictions"), _input(gt, "gt"), protocol)


def language(predictions, pretokenized: bool = False) -> dict:
    """`saqa eval language`: BLEU-1..4, ROUGE-L, CIDEr (pycocoevalcap's numbers)."""
    return _saqa.eval_language(_input(predictions, "predictions"), pretokenized)


def qa(predictions, qa=None) -> dict:
    """`saqa eval qa`: a score for every SA-QA task."""
    return _saqa.eval_qa(_input(predictions, "predictions"), _input(qa, "qa"))
