"""One SA-QA generation run spread over a Ray cluster, then combined.

    python examples/ray_generate.py --parts 64 --out /shared/run \
        --dataroot /data/nuscenes --version v1.0-trainval --openlane /data/openlane \
        --format webdataset [--address auto]

Each Ray task generates one scene shard, `saqa.generate(..., shard=(k, n))`,
into OUT/part-K (records depend only on the seed and the sample, so a part
is the same whichever machine makes it), and the driver then writes
OUT/combined with `saqa.combine` in shard order: qa.jsonl byte for byte the
single-process run's, one saqa-index.json over every part's shards. OUT
must be on a file system every node sees. Without --address it starts a
local cluster of --cpus CPUs (how the tests run it). A part whose worker
dies is run again by Ray (its task retries; the part replaces its own
folder); an error in a part fails the run with the part's message. With
--resume, a part an earlier run finished (its summary.json is there) is kept.
"""

import argparse
import json
import pathlib
import sys

import ray

import saqa


@ray.remote
def generate_part(k: int, n: int, out: str, options: dict) -> dict:
    """Scene shard k of n into `out`; returns its summary."""
    db = saqa.Source(
        dataroot=options["dataroot"], version=options["version"], openlane=options["openlane"]
    )
    return saqa.generate(
        out,
        db=db,
        split=options["split"],
        seed=options["seed"],
        shard=(k, n),
        format=options["format"],
        shard_size=options["shard_size"],
        per_sample=options["per_sample"],
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, required=True)
    ap.add_argument("--parts", type=int, required=True, help="scene shards, one Ray task each")
    ap.add_argument("--address", help="a running Ray cluster (e.g. auto); default: start a local one")
    ap.add_argument("--cpus", type=int, default=2, help="CPUs of the local cluster")
    ap.add_argument("--cpus-per-part", type=float, default=1)
    ap.add_argument("--dataroot")
    ap.add_argument("--version")
    ap.add_argument("--openlane")
    ap.add_argument("--split", default="train")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--per-sample", type=int, default=1)
    ap.add_argument("--format", default="webdataset", help="jsonl, webdataset or parquet")
    ap.add_argument("--shard-size", default=None, help="the size of one shard file (webdataset, parquet); default 1G")
    ap.add_argument("--resume", action="store_true", help="keep parts an earlier run finished")
    args = ap.parse_args(argv)

    if args.address:
        ray.init(address=args.address)
    else:
        ray.init(num_cpus=args.cpus, include_dashboard=False)
    options = {
        "dataroot": args.dataroot,
        "version": args.version,
        "openlane": args.openlane,
        "split": args.split,
        "seed": args.seed,
        "per_sample": args.per_sample,
        "format": args.format,
        "shard_size": args.shard_size,
    }
    parts = [args.out / f"part-{k:05d}" for k in range(args.parts)]
    pending = [
        generate_part.options(num_cpus=args.cpus_per_part).remote(k, args.parts, str(p), options)
        for k, p in enumerate(parts)
        if not (args.resume and (p / "summary.json").is_file())
    ]
    ray.get(pending)
    combined = saqa.combine(parts, args.out / "combined")
    print(json.dumps({k: combined[k] for k in ("parts", "records", "format", "files", "copied")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
