"""examples/lvldrive_torch.py: the Q-Former's carrier tokens in a Hugging Face
VLM's input sequence (a tiny LLaVA from its config classes, no download),
trained on saqa's loader under torchrun with DDP on 2 processes: the loss
falls, the gates leave zero, every val question gets a generated answer, and
saqa.eval.qa scores them."""

import json
import pathlib
import subprocess
import sys

import pytest

from conftest import ROOT


@pytest.mark.slow
def test_a_few_ddp_steps_train_and_the_answers_are_scored(tmp_path):
    pytest.importorskip("transformers", reason="scripts/test-python installs transformers")
    torchrun = pathlib.Path(sys.executable).with_name("torchrun")  # it comes with torch
    p = subprocess.run(
        [str(torchrun), "--standalone", "--nproc_per_node=2", str(ROOT / "examples" / "lvldrive_torch.py"),
         "--out", str(tmp_path), "--steps", "40"],
        capture_output=True, text=True, timeout=900,
    )
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["world_size"] == 2 and report["steps"] == 40
    assert report["loss_last"] < 0.8 * report["loss_first"], report
    assert any(abs(g) > 0 for layer in report["gates"] for g in layer), "the gates learned"
    records = [json.loads(line) for line in open(tmp_path / "val" / "qa.jsonl")]
    answers = [json.loads(line) for line in open(tmp_path / "answers.jsonl")]
    assert [a["id"] for a in answers] == [r["id"] for r in records]
    assert all(isinstance(a["prediction"], str) for a in answers)
    scores = report["eval"]
    assert scores["n"] == len(records) and scores["n_missing"] == 0
    assert set(scores["tasks"]) == {"SP-01", "SR-02"}
    assert 0.0 <= scores["tasks"]["SP-01"]["metrics"]["accuracy"] <= 1.0

