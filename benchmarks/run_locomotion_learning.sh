#!/usr/bin/env bash
# The Hopper comparison on a 2-core CPU: RPO, SHAC and PPO, seeds 0-2, as two queues (one per core) in the background.
# Resumable: run it again and every run continues from its checkpoint (finished runs are skipped).
#     bash benchmarks/run_locomotion_learning.sh [budget] [env]       # then: python -m benchmarks.locomotion_learning --report
set -uo pipefail
cd "$(dirname "$0")/.."
budget=${1:-2000000}
env=${2:-WarpHopper-v0}
logs=benchmarks/results/locomotion/$env/logs
mkdir -p "$logs"
queue() {
    for run in "$@"; do
        algo=${run%:*}
        seed=${run#*:}
        python -m benchmarks.locomotion_learning --env "$env" --algo "$algo" --seed "$seed" --budget "$budget" \
            >> "$logs/${algo}_seed${seed}.log" 2>&1
    done
}
nohup bash -c "$(declare -f queue); env=$env budget=$budget logs=$logs; queue rpo:0 shac:1 rpo:2 ppo:1" > /dev/null 2>&1 &
nohup bash -c "$(declare -f queue); env=$env budget=$budget logs=$logs; queue shac:0 rpo:1 shac:2 ppo:0 ppo:2" > /dev/null 2>&1 &
echo "started two queues; logs in $logs"
