"""saqa's benchmarks as lmms-eval tasks.

`write_tasks(out, qa=..., grounding=...)` (or `python -m saqa.harness --qa F --grounding G --out DIR`)
writes a task folder for lmms-eval (`--include_path DIR`): one task per SA-QA task (`saqa_sp01` ..
`saqa_sr04`), the group `saqa` over the eight, and `saqa_grounding` for the 3D-grounding benchmark.
The folder holds a copy of each benchmark file under `data/`, the documents lmms-eval reads (id,
question, and the absolute paths of the images the model sees: the six cameras, a prompted camera's
rendered image in place of its original), the YAML files, a `utils.py` that calls this module, and
`saqa-harness.json` with the SHA-256 of every data file and the benchmarks' ids.

A task's metrics are computed by saqa's own evaluators (`saqa.eval.qa`, `saqa.eval.grounding`) over
the answered documents, so the numbers lmms-eval prints are `saqa eval`'s numbers for those answers.
An empty or truncated answer is scored as `saqa eval` scores it (unparsed). A task folder whose data
changed after it was written is refused by hash before anything is scored.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import shutil
import tempfile

from . import eval as _eval
from ._saqa import SaqaError

MANIFEST = "saqa-harness.json"

#: Each SA-QA task's lmms-eval name and the `saqa eval qa` metrics it reports.
QA_TASKS = {
    "SP-01": ("saqa_sp01", ["accuracy"]),
    "SP-02": ("saqa_sp02", ["iou", "class_accuracy", "center_error_m", "size_error_m", "yaw_error_deg", "size_success_25", "center_success_25"]),
    "SP-03": ("saqa_sp03", ["iou", "class_accuracy", "center_error_m", "size_error_m", "yaw_error_deg", "size_success_25", "center_success_25"]),
    "SP-04": ("saqa_sp04", ["iou", "class_accuracy", "center_error_m", "size_error_m", "yaw_error_deg", "size_success_25", "center_success_25"]),
    "SR-01": ("saqa_sr01", ["precision", "recall"]),
    "SR-02": ("saqa_sr02", ["accuracy", "iou", "center_error_m", "size_error_m", "size_success_25", "center_success_25"]),
    "SR-03": ("saqa_sr03", ["abs_error_m", "rel_error", "success_25"]),
    "SR-04": ("saqa_sr04", ["displacement_error_m"]),
}
#: The grounding task's name and the `saqa eval grounding` numbers it reports.
GROUNDING_TASK = ("saqa_grounding", ["miou", "class_accuracy"])
#: Error metrics (lower is better); every other metric is higher-is-better.
LOWER_IS_BETTER = {"center_error_m", "size_error_m", "yaw_error_deg", "abs_error_m", "rel_error", "displacement_error_m"}

_UTILS = '''"""lmms-eval functions of saqa's tasks: written by saqa.harness.write_tasks; they call saqa."""
import pathlib

from saqa import harness as _harness

_tasks = _harness.Tasks(pathlib.Path(__file__).resolve().parent)
doc_to_visual = _tasks.doc_to_visual
doc_to_text = _tasks.doc_to_text
process_results = _tasks.process_results


def __getattr__(name):
    return _tasks.aggregation(name)
'''


def _sha256(path: pathlib.Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _records(path: pathlib.Path) -> list[dict]:
    out = []
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if line.strip():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as e:
                raise SaqaError(f"{path}:{n}: not JSON ({e})") from None
    if not out:
        raise SaqaError(f"{path}: no records (the file is empty)")
    return out


def _dataroot_of_run(qa: pathlib.Path) -> pathlib.Path:
    run = qa.with_name("saqa-run.json")
    if not run.is_file():
        raise SaqaError(f"{qa}: no saqa-run.json beside it (a qa.jsonl that saqa generate wrote has one): "
                        "its original camera images cannot be found")
    return pathlib.Path(json.loads(run.read_text())["dataroot"])


def _yaml(task: str, docs: str, metrics: list[str], key: str) -> str:
    lines = [
        f"task: {task}",
        "dataset_path: json",
        "dataset_kwargs:",
        "  data_files:",
        f"    test: {docs}",
        "test_split: test",
        "output_type: generate_until",
        "doc_to_visual: !function utils.doc_to_visual",
        "doc_to_text: !function utils.doc_to_text",
        "doc_to_target: answer",
        "process_results: !function utils.process_results",
        "generation_kwargs:",
        "  max_new_tokens: 128",
        "  do_sample: false",
        "metric_list:",
    ]
    for m in metrics:
        lines += [
            f"  - metric: {m}",
            f"    aggregation: !function utils.agg__{key}__{m}",
            f"    higher_is_better: {'false' if m in LOWER_IS_BETTER else 'true'}",
        ]
    return "\n".join(lines) + "\n"


def write_tasks(out, qa=None, grounding=None, db=None) -> dict:
    """Write the lmms-eval task folder `out` (absent or empty) for a generated `qa.jsonl` and/or a
    grounding benchmark file (`saqa bench grounding`); `db` (a `saqa.Source`) finds the grounding
    records' camera images (default: the dataroot the benchmark's manifest names). Returns the
    folder's manifest as a dict. The folder is written whole or not at all."""
    if qa is None and grounding is None:
        raise SaqaError("give the benchmarks to write as tasks: qa=... and/or grounding=...")
    out = pathlib.Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise SaqaError(f"{out}: exists and is not an empty folder; give a new folder for the tasks")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        manifest = _write(tmp, out, qa, grounding, db)
        if out.exists():
            out.rmdir()
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def _write(tmp: pathlib.Path, out: pathlib.Path, qa, grounding, db) -> dict:
    data = tmp / "data"
    data.mkdir()
    final_data = out.resolve() / "data"
    files: dict[str, str] = {}
    benchmarks: dict[str, dict] = {}
    group = []
    if qa is not None:
        qa = pathlib.Path(qa).resolve()
        records = _records(qa)
        # Checks qa.jsonl against its run record, when it has one, and names it.
        report = _eval.qa([{"id": r["id"], "prediction": ""} for r in records], qa=qa)
        if "benchmark" in report:
            benchmarks["qa"] = report["benchmark"]
        dataroot = _dataroot_of_run(qa)
        shutil.copyfile(qa, data / "qa.jsonl")
        by_task: dict[str, list[dict]] = {}
        for r in records:
            visuals = [str((qa.parent if im["rendered"] else dataroot) / im["path"]) for im in r["images"]]
            by_task.setdefault(r["task"], []).append(
                {"id": r["id"], "task": r["task"], "question": r["question"], "answer": r["answer"], "visuals": visuals}
            )
        for code, (name, metrics) in QA_TASKS.items():
            if code not in by_task:
                continue
            docs = data / f"{name}.jsonl"
            docs.write_text("".join(json.dumps(d) + "\n" for d in by_task[code]))
            (tmp / f"{name}.yaml").write_text(_yaml(name, str(final_data / docs.name), metrics, name))
            group.append(name)
    if grounding is not None:
        grounding = pathlib.Path(grounding).resolve()
        manifest_path = grounding.with_name(grounding.name + ".manifest.json")
        if db is None:
            if not manifest_path.is_file():
                raise SaqaError(f"{grounding}: no manifest beside it to find its dataroot; pass db=saqa.Source(...)")
            from . import Source

            m = json.loads(manifest_path.read_text())
            db = Source(dataroot=m["data"]["dataroot"], version=m["data"]["version"])
        records = _records(grounding)
        report = _eval.grounding([{"id": r["id"], "prediction": ""} for r in records], bench=grounding)
        if "benchmark" in report:
            benchmarks["grounding"] = report["benchmark"]
        shutil.copyfile(grounding, data / "grounding.jsonl")
        cameras: dict[str, list[str]] = {}
        grounding_docs = []
        for r in records:
            if r["sample_token"] not in cameras:
                cams = db.inspect(r["sample_token"])["cameras"]
                cameras[r["sample_token"]] = [os.path.abspath(c["image_path"]) for c in cams]
            grounding_docs.append({"id": r["id"], "task": "grounding", "question": r["question"],
                                   "answer": r["answer"], "visuals": cameras[r["sample_token"]]})
        name, metrics = GROUNDING_TASK
        (data / f"{name}.jsonl").write_text("".join(json.dumps(d) + "\n" for d in grounding_docs))
        (tmp / f"{name}.yaml").write_text(_yaml(name, str(final_data / f"{name}.jsonl"), metrics, name))
    if group:
        (tmp / "saqa.yaml").write_text("group: saqa\ntask:\n" + "".join(f"  - {t}\n" for t in group))
    (tmp / "utils.py").write_text(_UTILS)
    for f in sorted(data.iterdir()):
        files[f"data/{f.name}"] = _sha256(f)
    manifest = {"benchmarks": benchmarks, "files": files}
    (tmp / MANIFEST).write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


class Tasks:
    """The runtime side of a task folder: what its `utils.py` hands to lmms-eval."""

    def __init__(self, folder):
        self.folder = pathlib.Path(folder)
        self._checked = False
        self._qa = None
        self._grounding = None

    def _check(self) -> None:
        if self._checked:
            return
        path = self.folder / MANIFEST
        if not path.is_file():
            raise SaqaError(f"{self.folder}: no {MANIFEST}; write the folder with saqa.harness.write_tasks")
        manifest = json.loads(path.read_text())
        for rel, want in manifest["files"].items():
            f = self.folder / rel
            got = _sha256(f) if f.is_file() else "missing"
            if got != want:
                raise SaqaError(f"{f}: changed after saqa wrote the task folder (SHA-256 {got}, {MANIFEST} says "
                                f"{want}); write the tasks again from the benchmark")
        self._checked = True

    def doc_to_visual(self, doc):
        from PIL import Image

        self._check()
        return [Image.open(p).convert("RGB") for p in doc["visuals"]]

    def doc_to_text(self, doc, lmms_eval_specific_kwargs=None):
        kw = lmms_eval_specific_kwargs or {}
        return f"{kw.get('pre_prompt', '')}{doc['question']}{kw.get('post_prompt', '')}"

    def process_results(self, doc, results):
        self._check()
        answer = results[0] if results else ""
        if not isinstance(answer, str):
            answer = ""
        metrics = GROUNDING_TASK[1] if doc["task"] == "grounding" else QA_TASKS[doc["task"]][1]
        return {m: {"id": doc["id"], "prediction": answer} for m in metrics}

    def aggregation(self, name: str):
        if not name.startswith("agg__"):
            raise AttributeError(name)
        _, task, metric = name.split("__", 2)

        def aggregate(items):
            self._check()
            ids = {i["id"] for i in items}
            if task == GROUNDING_TASK[0]:
                if self._grounding is None:
                    self._grounding = _records(self.folder / "data/grounding.jsonl")
                bench = [r for r in self._grounding if r["id"] in ids]
                return _eval.grounding(list(items), bench=bench)[metric]
            if self._qa is None:
                self._qa = _records(self.folder / "data/qa.jsonl")
            code = next(c for c, (n, _) in QA_TASKS.items() if n == task)
            records = [r for r in self._qa if r["id"] in ids]
            scores = _eval.qa(list(items), qa=records)["tasks"][code]["metrics"]
            return scores.get(metric, float("nan"))

        aggregate.__name__ = name
        return aggregate


def main(argv=None) -> None:
    p = argparse.ArgumentParser(prog="python -m saqa.harness", description=write_tasks.__doc__)
    p.add_argument("--qa", help="a qa.jsonl that saqa generate wrote")
    p.add_argument("--grounding", help="a grounding benchmark that saqa bench grounding wrote")
    p.add_argument("--out", required=True, help="the task folder to write (absent or empty)")
    a = p.parse_args(argv)
    m = write_tasks(a.out, qa=a.qa, grounding=a.grounding)
    print(f"wrote lmms-eval tasks to {a.out} ({len(m['files'])} data files); run lmms-eval with --include_path {a.out}")


if __name__ == "__main__":
    main()
