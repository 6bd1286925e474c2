#!/usr/bin/env bash
# Long runs on one GPU, side by side (the GPU is launch-bound at these sizes, so three processes overlap): RPO and SHAC
# on Ant for 20M env steps, RPO on Hopper for 5M, 4096 envs each, graphs on; then the gradient-outlier analysis of the
# Ant RPO policy. After benchmarks/run_gpu.sh on the same machine (its kernel cache). Curves, SB3 progress files and
# the analysis go to $OUT (at most 8 files come back). Usage: bash benchmarks/run_gpu_learning.sh [seconds per run]
set -uo pipefail
out=${OUT:-benchmarks/results/gpu}
limit=${1:-420}
mkdir -p "$out"
[ -f "$HOME/gpu-stage/env.sh" ] && source "$HOME/gpu-stage/env.sh"
export PYTHONPATH=$PWD:$PWD/envs:${PYTHONPATH:-} PYTHONUNBUFFERED=1
runs=/tmp/gpu_runs
common=(--device cuda:0 --n-envs 4096 --eval-episodes 64 --results "$runs")
timeout "$limit" python -m benchmarks.locomotion_learning --env WarpAnt-v0 --algo rpo --budget 20000000 --eval-every 2000000 "${common[@]}" > /tmp/ant_rpo.log 2>&1 &
timeout "$limit" python -m benchmarks.locomotion_learning --env WarpAnt-v0 --algo shac --budget 20000000 --eval-every 2000000 "${common[@]}" > /tmp/ant_shac.log 2>&1 &
timeout "$limit" python -m benchmarks.locomotion_learning --env WarpHopper-v0 --algo rpo --budget 5000000 --eval-every 500000 "${common[@]}" > /tmp/hopper_rpo.log 2>&1 &
wait
for name in ant_rpo ant_shac hopper_rpo; do echo "== $name"; grep -v '^Module\|^Warp \|^   ' /tmp/$name.log | tail -n 40; done > "$out/learning_logs.txt"
cp $runs/WarpAnt-v0/rpo_seed0/curve.json "$out/ant_rpo_curve.json"
cp $runs/WarpAnt-v0/shac_seed0/curve.json "$out/ant_shac_curve.json"
cp $runs/WarpHopper-v0/rpo_seed0/curve.json "$out/hopper_rpo_curve.json"
cp $runs/WarpAnt-v0/rpo_seed0/progress.csv "$out/ant_rpo_progress.csv"
cp $runs/WarpAnt-v0/shac_seed0/progress.csv "$out/ant_shac_progress.csv"
cp $runs/WarpHopper-v0/rpo_seed0/progress.csv "$out/hopper_rpo_progress.csv"
timeout 60 python -m benchmarks.gradient_outliers --env WarpAnt-v0 --device cuda:0 --num-envs 4096 --windows 4 \
    --model $runs/WarpAnt-v0/rpo_seed0/model.zip --tag ant_gpu > "$out/gradient_outliers.txt" 2>&1
# The GPU tests last, in what time is left (RUN_TESTS=0 leaves them out); their output joins the outlier file.
if [ "${RUN_TESTS:-1}" = 1 ]; then
    timeout 100 python -m pytest tests/test_cuda.py tests/test_cuda_locomotion.py tests/test_data_parallel.py -m gpu -q -rA -p no:cacheprovider \
        >> "$out/gradient_outliers.txt" 2>&1
    echo "pytest rc=$?" >> "$out/gradient_outliers.txt"
fi
grep -v "^{" "$out/learning_logs.txt" | tail -n 60
grep -v '^Module\|^Warp \|^   ' "$out/gradient_outliers.txt" | tail -n 30
