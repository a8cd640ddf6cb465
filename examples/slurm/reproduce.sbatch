#!/bin/bash
# The protocol on one domain, split over a Slurm job array: one shard per array task, all
# writing into one output folder on a shared filesystem, then a dependent merge job that writes
# the outputs (byte for byte those of one process), or fails naming the units a shard left.
#
#   cargo build --release -p xtask                                    # once, before submitting
#   sbatch examples/slurm/reproduce.sbatch                            # 3cp in 8 shards
#   DOMAIN=cp ARGS="--quick" sbatch --array=0-3 examples/slurm/reproduce.sbatch
#
# Settings (environment): DOMAIN (default 3cp), and ARGS, OUT, XTASK, as examples/slurm/shard.sh
# says. The shard count is the array's task count. The binary is built for the instruction set
# of the machine that builds it (.cargo/config.toml); if the compute nodes differ, build with
# RUSTFLAGS="" or on a node. Submit from the workspace root.
#SBATCH --job-name=pgella-shard
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --time=02:00:00
#SBATCH --output=slurm-%A_%a.out
set -euo pipefail
WHAT="reproduce ${DOMAIN:-3cp}"
source "${SLURM_SUBMIT_DIR:-.}/examples/slurm/shard.sh"
