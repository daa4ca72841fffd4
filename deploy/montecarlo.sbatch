#!/usr/bin/env bash
# A Monte Carlo campaign as a Slurm job array: one task per shard; task I
# flies the run indices i with i mod N = I (`hil montecarlo --shard auto`
# takes I from SLURM_ARRAY_TASK_ID, so submit the array as 0-(N-1)). Each
# task writes RESULTS/shard-I; merge them once every task has ended:
#
#   jid=$(sbatch --parsable deploy/montecarlo.sbatch)
#   sbatch --dependency=afterok:$jid --export=ALL,RESULTS=results/$jid --wrap \
#     '"${HIL:-hil}" montecarlo merge "$RESULTS"/shard-* --out "$RESULTS"/merged'
#
# A failed or interrupted task is flown again, resuming its shard (the runs
# already in its runs.jsonl are skipped), either way:
#   scontrol requeue ${jid}_3                     # the same job, same RESULTS
#   sbatch --array=1,3 --export=ALL,RESULTS=results/$jid deploy/montecarlo.sbatch
# A partial resubmission must write into the first submission's RESULTS:
# the shard count is read from the shards already there (or SHARDS, or the
# campaign's `shards`), never from the partial array's size.
#
# Environment (defaults in brackets): HIL [hil], CAMPAIGN
# [campaigns/robustness.toml], RESULTS [results/$SLURM_ARRAY_JOB_ID],
# SHARDS [the campaign's `shards`, else the shards in RESULTS, else the
# array's size]. Outside Slurm (`bash deploy/montecarlo.sbatch`) the whole
# campaign is flown as one shard into RESULTS/shard-0 [results/local].
#SBATCH --job-name=hil-montecarlo
#SBATCH --array=0-9
#SBATCH --cpus-per-task=2
#SBATCH --mem=512M
#SBATCH --time=01:00:00
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=hil-montecarlo-%A_%a.log
set -euo pipefail

hil=${HIL:-hil}
campaign=${CAMPAIGN:-campaigns/robustness.toml}
results=${RESULTS:-results/${SLURM_ARRAY_JOB_ID:-local}}
shards=()
[ -z "${SHARDS:-}" ] || shards=(--shards "$SHARDS")

if [ -z "${SLURM_ARRAY_TASK_ID:-}" ]; then
  echo "montecarlo.sbatch: not a Slurm array task: flying the whole campaign into $results/shard-0" >&2
  exec "$hil" montecarlo --campaign "$campaign" --shard 0/1 \
    --jobs "${SLURM_CPUS_PER_TASK:-2}" --out "$results/shard-0"
fi
echo "montecarlo.sbatch: job ${SLURM_ARRAY_JOB_ID:-?} task $SLURM_ARRAY_TASK_ID (restart ${SLURM_RESTART_COUNT:-0}) on $(hostname) at $(date -u +%FT%TZ)" >&2
exec "$hil" montecarlo --campaign "$campaign" --shard auto "${shards[@]}" \
  --jobs "${SLURM_CPUS_PER_TASK:-2}" \
  --out "$results/shard-$SLURM_ARRAY_TASK_ID"
