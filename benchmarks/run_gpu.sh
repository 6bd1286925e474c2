#!/usr/bin/env bash
# The GPU measurements of one session, in one call of at most 10 minutes (an H100 or H200). Stage Warp first
# (benchmarks/README.md, "Staging for an offline GPU machine"), then from the repository root:  bash .gpu/b/install.sh && bash benchmarks/run_gpu.sh
# Results go under $OUT (the device tool's folder, at most 8 files) or benchmarks/results/gpu. Each part has its own
# time limit, so that one slow part cannot take the others' time; the kernel cache is warmed before anything is timed.
#   GEMMS="tile dense"   also profile the dense GEMM path
#   TRAIN_SECONDS=90     seconds of RPO training on Ant (4096 envs) at the end; 0 leaves it out
#   SKIP_TESTS=1         leave the GPU tests out
#   TRAINING_SPEED=1     also time RPO/SHAC iterations, eager, sync-free and captured (benchmarks/training_speed.py), and
#                        the code of an earlier commit unpacked under .gpu/old (git archive <commit> sb3_rpo envs
#                        benchmarks/training_speed.py benchmarks/common.py | tar -x -C .gpu/old), if present
#   THROUGHPUT=0         leave the throughput table out
#   PROFILE=0            leave the per-kernel profile out
#   TESTS_FIRST=1        run the GPU tests right after the warm-up (first results of a short call)
# A kernel cache built on a CPU machine (benchmarks/prebuild_cuda_kernels.py) and packed as
# .gpu/b/warp-cache-sm90.tar.xz is unpacked first: the warm-up then loads Newton's modules instead of compiling them.
set -uo pipefail
out=${OUT:-benchmarks/results/gpu}
tag=${GPU_TAG:-gpu}
mkdir -p "$out"
[ -f "$HOME/gpu-stage/env.sh" ] && source "$HOME/gpu-stage/env.sh"
export PYTHONPATH=$PWD:$PWD/envs:${PYTHONPATH:-} PYTHONUNBUFFERED=1
log="$out/run_gpu.txt"
nvidia-smi -L > "$log"
gpu_tests() {
    timeout 150 python -m pytest tests/test_cuda.py tests/test_cuda_locomotion.py tests/test_data_parallel.py -m gpu -q -rA -p no:cacheprovider \
        > /tmp/test_cuda.txt 2>&1
    echo "pytest rc=$?" >> "$log"
    tail -n 30 /tmp/test_cuda.txt >> "$log"
    cp /tmp/test_cuda.txt "$out/test_cuda.txt"
}
if [ -f .gpu/b/warp-cache-sm90.tar.xz ]; then
    mkdir -p "${WARP_CACHE_PATH:-$HOME/warp-cache}" && tar -C "${WARP_CACHE_PATH:-$HOME/warp-cache}" -xJf .gpu/b/warp-cache-sm90.tar.xz
    echo "prebuilt kernel cache unpacked" >> "$log"
fi
# 1. Warm Warp's kernel cache (Newton's Featherstone, the GEMM paths, graphs): nothing here is timed.
timeout 170 python -m benchmarks.profile_step --device cuda:0 --envs WarpAnt-v0 WarpHopper-v0 --num-envs 64 \
    --gemm ${GEMMS:-tile} --horizon 2 --repeats 1 --tag warmup > /tmp/warmup.txt 2>&1
echo "warm-up rc=$? ($(grep -c '(compiled)' /tmp/warmup.txt) modules compiled, $(grep -c '(cached)' /tmp/warmup.txt) loaded from the cache)" >> "$log"
grep "(compiled)" /tmp/warmup.txt | head -n 20 >> "$log"
[ "${SKIP_TESTS:-0}" != 1 ] && [ "${TESTS_FIRST:-0}" = 1 ] && gpu_tests
# 2. Per-kernel times of one step (where the time goes) at 4096 envs.
[ "${PROFILE:-1}" = 1 ] && timeout 70 python -m benchmarks.profile_step --device cuda:0 --envs WarpAnt-v0 WarpHopper-v0 --num-envs 4096 \
    --gemm ${GEMMS:-tile} --horizon 8 --tag "$tag" > "$out/profile.txt" 2>&1
echo "profile rc=$?" >> "$log"
cp benchmarks/results/profile_step_"$tag".json "$out/" 2>/dev/null
# 3. Throughput with and without graphs (writes locomotion_throughput_$tag.json into $out).
[ "${THROUGHPUT:-1}" = 1 ] && timeout 130 python -m benchmarks.locomotion_throughput --device cuda:0 --envs WarpAnt-v0 WarpHopper-v0 \
    --num-envs 4096 64 --recompute on --graphs both --repeats 2 --time-budget 120 --tag "$tag" \
    --out-dir "$out" > "$out/bench.txt" 2>&1
echo "throughput rc=$?" >> "$log"
# 4. Training speed and dR/du statistics: RPO on Ant, 4096 envs, graphs on, for TRAIN_SECONDS.
if [ "${TRAIN_SECONDS:-90}" -gt 0 ]; then
    timeout "${TRAIN_SECONDS:-90}" python -m benchmarks.locomotion_learning --env WarpAnt-v0 --algo rpo --device cuda:0 \
        --n-envs 4096 --budget 20000000 --eval-every 2000000 --eval-episodes 64 --results /tmp/gpu_runs > /tmp/train.txt 2>&1
    echo "training rc=$?" >> "$log"
    grep -v '^Module\|^Warp \|^   ' /tmp/train.txt | tail -n 20 >> "$log"
    cp /tmp/gpu_runs/WarpAnt-v0/rpo_seed0/curve.json "$out/ant_rpo_curve.json" 2>/dev/null
    cp /tmp/gpu_runs/WarpAnt-v0/rpo_seed0/progress.csv "$out/ant_rpo_progress.csv" 2>/dev/null
fi
# 4b. Seconds per training iteration and where they go, eager and sync-free most important rows first.
if [ "${TRAINING_SPEED:-0}" = 1 ]; then
    if [ -d .gpu/old/sb3_rpo ]; then
        (cd .gpu/old && PYTHONPATH=$PWD:$PWD/envs:${PYTHONPATH:-} timeout 60 python benchmarks/training_speed.py \
            --device cuda:0 --num-envs 4096 1024 16384 --iterations 3 --tag old_code) > "$out/training_speed_old.txt" 2>&1
        echo "training speed (earlier commit) rc=$?" >> "$log"
        cp .gpu/old/benchmarks/results/training_speed_old_code.json "$out/" 2>/dev/null
        grep "^|" "$out/training_speed_old.txt" >> "$log"
    fi
    timeout 100 python -m benchmarks.training_speed --device cuda:0 --envs WarpPendulum-v0 --num-envs 4096 1024 16384 \
        --iterations 3 --time-budget 80 --tag gpu_pendulum --out-dir "$out" > "$out/training_speed.txt" 2>&1
    echo "training speed (Pendulum) rc=$?" >> "$log"
    timeout 120 python -m benchmarks.training_speed --device cuda:0 --envs WarpAnt-v0 --num-envs 4096 1024 \
        --iterations 2 --time-budget 90 --tag gpu_ant --out-dir "$out" >> "$out/training_speed.txt" 2>&1
    echo "training speed (Ant) rc=$?" >> "$log"
    grep "^|" "$out/training_speed.txt" >> "$log"
fi
# 5. The GPU tests (TESTS_FIRST=1 runs them right after the warm-up instead, when the call's time is short).
[ "${SKIP_TESTS:-0}" != 1 ] && [ "${TESTS_FIRST:-0}" != 1 ] && gpu_tests
grep -h "graphed:\|kernels .* ms per step" "$out/profile.txt"
grep -hv '^{' "$out/bench.txt" | tail -n 16
cat "$log"
