#!/usr/bin/env bash
# Is RPO's update proximal on the robots, and does making it so help? A first pass on the 2-core CPU:
# WarpHopper-v0, 64 envs, 400k env steps, seeds 0 and 1, deterministic evaluations of 8 episodes every 131072 steps;
# each variant in its own results folder (benchmarks/results/proximal/<variant>), two queues for the two cores.
# Runs are resumable: started again, each continues from its checkpoint. Summary: python -m benchmarks.proximal_summary
set -uo pipefail
cd "$(dirname "$0")/.."
out=benchmarks/results/proximal
common=(--env WarpHopper-v0 --budget 400000 --eval-every 131072 --eval-episodes 8)
run() {  # variant algo seed [KEY=VALUE...]
    local variant=$1 algo=$2 seed=$3
    shift 3
    mkdir -p "$out/$variant"
    python -m benchmarks.locomotion_learning "${common[@]}" --algo "$algo" --seed "$seed" --results "$out/$variant" \
        ${1:+--set "$@"} > "$out/$variant/${algo}_seed${seed}.log" 2>&1
}
for seed in 0 1; do
    run shipped rpo "$seed"
    run rms rpo "$seed" dR_du_normalization=rms
    run shac shac "$seed"
done &
for seed in 0 1; do
    run rms_kl1 rpo "$seed" dR_du_normalization=rms kl_coef=1.0
    run target_kl rpo "$seed" target_kl=0.05
done &
wait
# then seeds 2 and 3 of the shipped settings and of dR_du_normalization=rms, the two variants that came out closest
for seed in 2 3; do run shipped rpo "$seed"; done &
for seed in 2 3; do run rms rpo "$seed" dR_du_normalization=rms; done &
wait
