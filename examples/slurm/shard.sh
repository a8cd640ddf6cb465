#!/bin/bash
# The body of examples/slurm/{reproduce,study}.sbatch: one array task's shard of `xtask WHAT`,
# and from the array's first task the merge job. Sourced with WHAT set (`reproduce 3cp`,
# `study experiments/studies/readings-cp.toml`); the settings below come from the environment.
#
#   ARGS     extra options for every step (`--quick`, `--config FILE`, `--seed N`, `--seeds N`)
#   OUT      the shared output folder (default: xtask's own default for WHAT)
#   SHARDS   the shard count; default and required value: the array's task count
#   XTASK    the binary (default target/release/xtask, built before submitting)
#   PGELLA_LOCAL_OUT=1   accept an OUT on a node-local filesystem (a one-node cluster)
set -euo pipefail

fail() { echo "pgella shard: $*" >&2; exit 2; }

cd "${SLURM_SUBMIT_DIR:-.}"
XTASK=${XTASK:-target/release/xtask}
[ -x "$XTASK" ] || fail "$XTASK not found or not executable: run 'cargo build --release -p xtask' in $(pwd) first (or set XTASK)"
[ -n "${SLURM_ARRAY_TASK_ID:-}" ] || fail "not a job array task: submit with --array=0-<N-1>"
count=${SLURM_ARRAY_TASK_COUNT:-}
[ -n "$count" ] || fail "SLURM_ARRAY_TASK_COUNT is not set (Slurm older than 17.11?); set SHARDS"
SHARDS=${SHARDS:-$count}
[ "$SHARDS" = "$count" ] || fail "SHARDS=$SHARDS but the array has $count tasks: every shard would be computed by the wrong number of processes; submit --array=0-$((SHARDS - 1)) or unset SHARDS"
[ "${SLURM_ARRAY_TASK_MIN:-0}" = 0 ] && [ "${SLURM_ARRAY_TASK_MAX:-$((count - 1))}" = $((count - 1)) ] \
    || fail "the array's task ids are ${SLURM_ARRAY_TASK_MIN:-?}-${SLURM_ARRAY_TASK_MAX:-?}; shards need --array=0-$((count - 1))"
threads=${SLURM_CPUS_PER_TASK:-1}
read -r -a args <<< "${ARGS:-}"
out=()
if [ -n "${OUT:-}" ]; then
    out=(--out "$OUT")
    # Every shard and the merge must see one folder: a node-local filesystem gives each node
    # its own, and the merge would find the other nodes' units missing.
    probe=$OUT
    while [ ! -e "$probe" ]; do probe=$(dirname "$probe"); done
    kind=$(stat -f -c %T "$probe")
    real=$(realpath -m "$OUT")
    if [ "${PGELLA_LOCAL_OUT:-0}" != 1 ] && { [ "$kind" = tmpfs ] || [[ "$real" == /tmp/* || "$real" == /var/tmp/* || "$real" == /dev/shm/* ]]; }; then
        fail "OUT=$OUT is on a node-local filesystem ($kind, $real): the shards on other nodes would not see each other's units; use a shared folder (or PGELLA_LOCAL_OUT=1 on a one-node cluster)"
    fi
fi
# A shard whose heartbeat is silent this long is taken over (a node that died).
export PGELLA_LOCK_STALE_SECS=${PGELLA_LOCK_STALE_SECS:-300}

if [ "$SLURM_ARRAY_TASK_ID" = 0 ]; then
    # The merge: after every array task ends, however it ends; it fails naming any unit the
    # shards left, and writes nothing then.
    merge=$(printf '%q ' "$XTASK" $WHAT "${args[@]}" "${out[@]}" --threads "$threads" --merge)
    sbatch --dependency=afterany:"$SLURM_ARRAY_JOB_ID" --job-name=pgella-merge --parsable \
        --cpus-per-task="$threads" --time="${MERGE_TIME:-01:00:00}" --output="${MERGE_OUTPUT:-slurm-%j-merge.out}" \
        --export=ALL --wrap="$merge"
fi
# shellcheck disable=SC2086 # WHAT is the subcommand and its argument, split on purpose.
exec "$XTASK" $WHAT "${args[@]}" "${out[@]}" --threads "$threads" --shard "$SLURM_ARRAY_TASK_ID/$SHARDS"
