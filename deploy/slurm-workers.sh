#!/usr/bin/env bash
# vip-review workers as a Slurm job array: each array task is one worker that reviews videos
# from the shared queue until none is left, then exits. Videos must be at the same paths on
# every node (a shared file system); the database must be reachable from every node.
#
#   vip-review enqueue /archive/2019/ --db "$VIP_DB"     # once, from any machine
#   sbatch --array=0-15 deploy/slurm-workers.sh            # 16 workers
#   vip-review render --db "$VIP_DB" --out report/         # when the queue is done (or to look meanwhile)
#
# A task that is killed (pre-emption, time limit, node failure) loses only the video under way:
# its lease runs out (--lease, default 60 s) and another worker takes it; a video is marked
# failed after three attempts. Requeueing the array is safe: done videos are never reviewed again.
#SBATCH --job-name=vip-review
#SBATCH --cpus-per-task=4
#SBATCH --mem=1200M            # ~300 MiB a video under review (--jobs) plus the scratch report
#SBATCH --time=24:00:00
#SBATCH --output=vip-review-%A_%a.log
set -euo pipefail
: "${VIP_DB:?set VIP_DB to the database URL, e.g. postgres://vip@db.example/archive}"
# Scratch on the node's local disk; each video's result goes to the database whole.
scratch="${TMPDIR:-/tmp}/vip-review-${SLURM_JOB_ID:-0}-${SLURM_ARRAY_TASK_ID:-0}"
trap 'rm -rf "$scratch"' EXIT
exec vip-review worker --db "$VIP_DB" --jobs "${VIP_JOBS:-1}" --threads "${SLURM_CPUS_PER_TASK:-0}" --scratch "$scratch" -q
