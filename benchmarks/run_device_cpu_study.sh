#!/usr/bin/env bash
# The CPU runs of one figure of benchmarks.study on a lent device machine's cores (16 there, 2 here), in one call of at
# most 10 minutes: its GPU is not used. After .gpu/b/install.sh (benchmarks/README.md, "Staging for an offline GPU machine"), from the repository root:
#   source ~/gpu-stage/env.sh && bash benchmarks/run_device_cpu_study.sh ablation --envs WarpCartPoleSwingUp-v0
# Extra arguments go to `python -m benchmarks.study run`; two figures may run at once (each in its own folder). The runs go under
# ~/device-study/<figure>/study, which outlives the call on a warm machine (a second call of the same command resumes
# the runs the time limit cut short, each from its last evaluation), and come back packed as $OUT/study_<figure>.tgz;
# unpack it over benchmarks/results/ (tar -xzf ... -C benchmarks/results). The models stay out of it (3 MB each on
# Hopper, 16 MiB a file come back) unless MODELS=1: a run cut short then resumes here too. Wall seconds
# of these runs are the device machine's, with JOBS runs sharing its cores.
set -uo pipefail
out=${OUT:-/tmp/device_out}
figure=$1
shift
mkdir -p "$out"
export PYTHONPATH=$PWD:$PWD/envs:${PYTHONPATH:-} PYTHONUNBUFFERED=1
runs=${DEVICE_STUDY:-$HOME/device-study}/$figure
mkdir -p "$runs"
{ nproc; python3 -c "import platform; print(platform.processor() or platform.machine())"; } > "$out/machine.txt" 2>&1
# its own process group, so that the time limit stops the runs it started too (a run stopped between two evaluations
# resumes from the earlier one)
log="$out/study_run_$figure.txt"
setsid python3 -m benchmarks.study run "$figure" --jobs "${JOBS:-15}" --results "$runs/study" "$@" > "$log" 2>&1 &
study=$!
(sleep "${LIMIT_S:-530}"; kill -INT -- -"$study"; sleep 5; kill -KILL -- -"$study") 2> /dev/null &
watchdog=$!
wait "$study"
echo "study rc=$?" >> "$log"
kill "$watchdog" 2> /dev/null
exclude=(--exclude=model.zip)
[ "${MODELS:-0}" = 1 ] && exclude=()
tar -C "$runs" "${exclude[@]}" -czf "$out/study_$figure.tgz" study
