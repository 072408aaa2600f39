#!/usr/bin/env bash
# Runs ON the GPU machine, in the copied working tree, after the wheel parts were sent
# (see bench/README.md): installs the wheels, then every GPU measurement of issues #9 and #10,
# the most important first, each under its own time limit so one slow part cannot eat the call.
#   run  carry=[".whl/small", ".whl/install_on_device.sh", ".whl/viewer", ".bench-data"]
#        command='bash bench/gpu_session.sh'   timeout_s=600
set -u
bash .whl/install_on_device.sh || exit 3
python3 -m pip install -q --no-index --no-deps --no-compile --target /root/site --upgrade .whl/viewer/*.whl
export PYTHONPATH=/root/site:$PWD PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader
# uint8 / float32 frames to the host, render_many, host work per frame, checks, PyVista: one JSON.
timeout 150 python -m bench.run_gpu --device cuda:0 --data .bench-data --out "$OUT" --only "frame phantom512"
mkdir -p "$OUT/viewer" "$OUT/skip"
# Viewer latencies through its own handlers (scripted drag, still frame, TF edit).
timeout 100 python -m bench.bench_viewer --device cuda:0 --scene phantom512 --data .bench-data --size 1024 \
    --out "$OUT/viewer" | grep -v '^ '
# Skip modes x block sizes (phantom ct-bone/ct-skin, embryo, engine) and the skip-map rebuild.
timeout 240 python -m bench.run_gpu --device cuda:0 --data .bench-data --out "$OUT/skip" --deadline 150 \
    --only "skip phantom512" "rebuild" "skip embryo" "skip engine"
ls -R "$OUT"
