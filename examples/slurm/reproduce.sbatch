#!/bin/bash
# The paper's protocol on one domain, split over a Slurm job array: one shard per array task,
# all writing into one output folder on a shared filesystem, then a dependent merge step that
# writes the outputs (byte for byte those of one process).
#
#   cargo build --release -p xtask                    # once, before submitting
#   sbatch examples/slurm/reproduce.sbatch            # 3cp in 8 shards (the defaults below)
#   DOMAIN=cp SHARDS=4 sbatch --array=0-3 examples/slurm/reproduce.sbatch
#
# The binary is built for the instruction set of the machine that builds it
# (.cargo/config.toml); if the compute nodes differ, build with RUSTFLAGS="" or on a node.
# Submitted once, it submits the merge itself (afterany, so a merge also runs when a shard
# failed: it then computes, or waits for, whatever the shards left). Run from the workspace root.
#SBATCH --job-name=pgella-shard
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%A_%a.out

set -euo pipefail
DOMAIN=${DOMAIN:-3cp}
SHARDS=${SHARDS:-8}
OUT=${OUT:-runs/$DOMAIN}
# A shard whose heartbeat is silent this long is taken over (a node that died).
export PGELLA_LOCK_STALE_SECS=${PGELLA_LOCK_STALE_SECS:-300}

XTASK=${XTASK:-target/release/xtask}
[ -x "$XTASK" ] || { echo "$XTASK not found: run 'cargo build --release -p xtask' first" >&2; exit 1; }
"$XTASK" reproduce "$DOMAIN" --out "$OUT" --threads "$SLURM_CPUS_PER_TASK" --shard "$SLURM_ARRAY_TASK_ID/$SHARDS"

if [ "$SLURM_ARRAY_TASK_ID" = 0 ]; then
    sbatch --dependency=afterany:"$SLURM_ARRAY_JOB_ID" --job-name=pgella-merge \
        --cpus-per-task="$SLURM_CPUS_PER_TASK" --time=02:00:00 --output=slurm-%j-merge.out \
        --wrap="$XTASK reproduce $DOMAIN --out $OUT --threads $SLURM_CPUS_PER_TASK --resume"
fi
