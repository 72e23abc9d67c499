"""The table of scripts/bench-shards: BIN REPEATS."""

import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import time

bin_, repeats = sys.argv[1], int(sys.argv[2])
work = pathlib.Path("target/bench-shards")
work.mkdir(parents=True, exist_ok=True)
demo = work / "demo"
if not (demo / "nuscenes").is_dir():
    subprocess.run([bin_, "synth", "--preset", "demo", "--out", str(demo)], check=True, capture_output=True)
worlds = {
    "example data": [],
    "demo world": ["--dataroot", str(demo / "nuscenes"), "--openlane", str(demo / "openlane")],
}
# One thread: the figures are per core.
env = dict(os.environ, RAYON_NUM_THREADS="1")


def written(out: pathlib.Path) -> tuple[int, int]:
    files = [p for p in out.rglob("*") if p.is_file() and not p.name.startswith(".")]
    return len(files), sum(p.stat().st_size for p in files)


print("| data | format | records | seconds (1 thread) | records/s | files | MB written | time vs loose |")
print("|---|---|---|---|---|---|---|---|")
for world, args in worlds.items():
    # The formats take turns, repeat by repeat, so that a drift of the machine hits them alike.
    formats = ["jsonl", "webdataset", "parquet"]
    times = {f: [] for f in formats}
    sizes = {}
    for _ in range(repeats):
        for fmt in formats:
            out = work / fmt
            if out.exists():
                shutil.rmtree(out)
            # Each run starts with nothing of another's left to write back.
            os.sync()
            t = time.perf_counter()
            subprocess.run(
                [bin_, "generate", "--split", "train", "--format", fmt, "--out", str(out), *args],
                check=True, capture_output=True, env=env,
            )
            times[fmt].append(time.perf_counter() - t)
            sizes[fmt] = (sum(1 for _ in open(out / "qa.jsonl")), *written(out))
    loose_s = statistics.median(times["jsonl"])
    for fmt in formats:
        s = statistics.median(times[fmt])
        records, files, size = sizes[fmt]
        name = "jsonl (loose images)" if fmt == "jsonl" else fmt
        print(f"| {world} | {name} | {records} | {s:.2f} | {records / s:.0f} | {files} | {size / 1e6:.1f} | {s / loose_s:.2f} |")
