#!/usr/bin/env bash
# A Monte Carlo campaign as a Slurm job array: one task per shard, each
# flying the run indices i with i mod N = (SLURM_ARRAY_TASK_ID - min);
# `hil montecarlo --shard auto` reads SLURM_ARRAY_TASK_ID,
# SLURM_ARRAY_TASK_COUNT and SLURM_ARRAY_TASK_MIN. Each task writes its
# own directory; merge them once every task has ended:
#
#   jid=$(sbatch --parsable deploy/montecarlo.sbatch)
#   sbatch --dependency=afterok:$jid --wrap \
#     "hil montecarlo merge results/$jid/shard-* --out results/$jid/merged"
#
# Environment (defaults in brackets): HIL [hil], CAMPAIGN
# [campaigns/robustness.toml], RESULTS [results/$SLURM_ARRAY_JOB_ID].
# A requeued task resumes its shard (runs in its runs.jsonl are skipped).
#SBATCH --job-name=hil-montecarlo
#SBATCH --array=0-9
#SBATCH --cpus-per-task=2
#SBATCH --mem=512M
#SBATCH --time=01:00:00
#SBATCH --requeue
#SBATCH --output=hil-montecarlo-%A_%a.log
set -euo pipefail

hil=${HIL:-hil}
campaign=${CAMPAIGN:-campaigns/robustness.toml}
results=${RESULTS:-results/${SLURM_ARRAY_JOB_ID:-local}}

exec "$hil" montecarlo --campaign "$campaign" --shard auto \
  --jobs "${SLURM_CPUS_PER_TASK:-2}" \
  --out "$results/shard-$SLURM_ARRAY_TASK_ID"
