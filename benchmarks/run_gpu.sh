#!/usr/bin/env bash
# The GPU measurements of one session, in one go (an H100 or H200). Stage Warp first (../shared/gpu/README.md), then
# from the repository root:  bash .gpu/b/install.sh && bash benchmarks/run_gpu.sh
# Results go under $OUT (the device tool's folder) or benchmarks/results/gpu. Each part has its own time limit, so
# that one slow part cannot take the others' time; the kernel cache is warmed before anything is timed.
set -uo pipefail
out=${OUT:-benchmarks/results/gpu}
mkdir -p "$out"
[ -f "$HOME/gpu-stage/env.sh" ] && source "$HOME/gpu-stage/env.sh"
export PYTHONPATH=$PWD:$PWD/envs:${PYTHONPATH:-} PYTHONUNBUFFERED=1
nvidia-smi -L > "$out/gpu.txt"
log="$out/run_gpu.txt"
# 1. Warm Warp's kernel cache (Newton's Featherstone, the tile and dense GEMM paths, graphs): nothing here is timed.
timeout 190 python benchmarks/profile_step.py --device cuda:0 --envs WarpAnt-v0 WarpHopper-v0 --num-envs 64 \
    --gemm tile dense --horizon 2 --repeats 1 --tag warmup > "$out/warmup.txt" 2>&1
echo "warm-up rc=$?" | tee -a "$log"
# 2. Per-kernel times of one step (where the time goes), tile and dense GEMM, 4096 envs.
timeout 90 python benchmarks/profile_step.py --device cuda:0 --envs WarpAnt-v0 WarpHopper-v0 --num-envs 4096 \
    --gemm tile dense --horizon 8 --tag "${GPU_TAG:-gpu}" > "$out/profile.txt" 2>&1
echo "profile rc=$?" | tee -a "$log"
cp benchmarks/results/profile_step_"${GPU_TAG:-gpu}".json "$out/" 2>/dev/null
# 3. Throughput with and without graphs.
timeout 150 python benchmarks/locomotion_throughput.py --device cuda:0 --envs WarpAnt-v0 WarpHopper-v0 \
    --num-envs 4096 64 --recompute on --graphs both --repeats 2 --time-budget 140 --tag "${GPU_TAG:-gpu}" \
    --out-dir "$out" > "$out/bench.txt" 2>&1
echo "throughput rc=$?" | tee -a "$log"
# 4. The GPU tests (SKIP_TESTS=1 leaves them out).
[ "${SKIP_TESTS:-0}" = 1 ] || timeout 120 python -m pytest tests/test_cuda.py tests/test_cuda_locomotion.py -m gpu -q -rA -p no:cacheprovider \
    > "$out/test_cuda.txt" 2>&1
echo "pytest rc=$?" | tee -a "$log"
tail -n 4 "$out/test_cuda.txt"
grep -h "graphed:\|kernels .* ms per step" "$out/profile.txt"
grep -hv '^{' "$out/bench.txt" | tail -n 30
