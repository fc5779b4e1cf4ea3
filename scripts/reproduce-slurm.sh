#!/usr/bin/env bash
# Run `terrastride reproduce` (or a `characterise` or `optimum`) as a Slurm array job: one
# array task per part of the run, then one task that merges the parts into the report.
#
#   sbatch --array=1-8 scripts/reproduce-slurm.sh            # the parts, 8 of them
#   sbatch --dependency=afterok:JOBID scripts/reproduce-slurm.sh merge
#
# Each part writes parts/shard-K-of-N.json; the merge writes reproduce-report/ (for
# `characterise` and `optimum`: parts/report.txt). Set TERRASTRIDE to the binary (default:
# target/release/terrastride, built beforehand with `cargo build --release` on a node that
# shares this directory), and TERRASTRIDE_RUN to split another command, with its options
# (split at spaces), for the parts and the merge alike:
#   export TERRASTRIDE_RUN="characterise --terrain mulch"
#   sbatch --export=ALL --array=1-8 …; sbatch --export=ALL --dependency=… … merge
#SBATCH --job-name=terrastride-reproduce
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=00:30:00
#SBATCH --output=parts/%x-%A_%a.out
set -euo pipefail
bin="${TERRASTRIDE:-target/release/terrastride}"
read -r -a run <<<"${TERRASTRIDE_RUN:-reproduce}"
mkdir -p parts
export RAYON_NUM_THREADS="${SLURM_CPUS_PER_TASK:-1}"
if [ "${1:-}" = "merge" ]; then
  if [ "${run[0]}" = "reproduce" ]; then
    exec "$bin" merge parts --out reproduce-report
  fi
  exec "$bin" merge parts >parts/report.txt
fi
: "${SLURM_ARRAY_TASK_ID:?run as an array job: sbatch --array=1-N}"
: "${SLURM_ARRAY_TASK_COUNT:?run as an array job: sbatch --array=1-N}"
exec "$bin" "${run[@]}" --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" --out parts
