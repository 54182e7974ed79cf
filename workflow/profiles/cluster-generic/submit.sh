#!/usr/bin/env bash
# Local stand-in for a cluster submit command: run the Snakemake job script ($1) as a detached process and
# print its id, as sbatch/qsub would print a job id. Replace with e.g. `sbatch --parsable "$1"`.
set -euo pipefail
nohup bash "$1" > "${1}.out" 2>&1 < /dev/null &
echo $!
