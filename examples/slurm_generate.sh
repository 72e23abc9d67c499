#!/usr/bin/env bash
# One SA-QA generation run as a Slurm job array, then combined:
#
#   export PARTS=64 OUT=/shared/run SAQA_ARGS="--dataroot /data/nuscenes --version v1.0-trainval \
#     --openlane /data/openlane --format webdataset"
#   job=$(sbatch --parsable --array=0-$((PARTS-1)) examples/slurm_generate.sh)
#   sbatch --dependency=afterok:$job examples/slurm_generate.sh combine
#
# Array task K generates scene shard K/PARTS into OUT/part-K (zero-padded);
# `combine` writes OUT/combined from the parts in shard order (qa.jsonl the
# single-process run's bytes). OUT must be on a file system every node sees.
# Run by hand, SLURM_ARRAY_TASK_ID=K does what array task K does.
#SBATCH --job-name=saqa-generate
#SBATCH --cpus-per-task=8
#SBATCH --output=saqa-generate-%A_%a.log
set -euo pipefail
SAQA=${SAQA:-saqa}
PARTS=${PARTS:?set PARTS, the number of scene shards}
OUT=${OUT:?set OUT, the run folder (on a shared file system)}
read -r -a extra <<< "${SAQA_ARGS:-}"
part() { printf '%s/part-%05d' "$OUT" "$1"; }

if [ "${1:-}" = combine ]; then
  parts=()
  for ((k = 0; k < PARTS; k++)); do parts+=("$(part "$k")"); done
  exec "$SAQA" combine "${parts[@]}" --out "$OUT/combined"
fi
k=${SLURM_ARRAY_TASK_ID:?run under sbatch --array=0-$((PARTS - 1)), or set SLURM_ARRAY_TASK_ID}
exec "$SAQA" generate "${extra[@]}" --shard "$k/$PARTS" --out "$(part "$k")"
