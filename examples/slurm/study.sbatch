#!/bin/bash
# A study (`cargo xtask study FILE`) split over a Slurm job array, as reproduce.sbatch splits a
# run: the units of all its variants, one shard per array task, then the merge job.
#
#   cargo build --release -p xtask                                    # once, before submitting
#   STUDY=experiments/studies/readings-cp.toml sbatch --array=0-15 examples/slurm/study.sbatch
#
# Settings (environment): STUDY (required), and ARGS, OUT, XTASK, as examples/slurm/shard.sh says.
#SBATCH --job-name=pgella-study
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --time=04:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
[ -n "${STUDY:-}" ] || { echo "pgella shard: set STUDY to the study file" >&2; exit 2; }
WHAT="study $STUDY"
source "${SLURM_SUBMIT_DIR:-.}/examples/slurm/shard.sh"
