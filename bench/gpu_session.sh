#!/usr/bin/env bash
# Runs ON the GPU machine, in the copied working tree, after the wheel parts were sent
# (see bench/README.md; bench/pack_wheels.sh makes 3 parts of warp-lang + vtk): installs them, then every GPU measurement of issues #9, #10 and #17,
# the most important first, each under its own time limit so one slow part cannot eat the call.
#   run  carry=[".whl/small", ".whl/install_on_device.sh", ".whl/viewer", ".bench-data"]
#        command='bash bench/gpu_session.sh'   timeout_s=600
# PARTS picks what runs (default: the 0.2 set); a later call on new code can pass e.g.
#   PARTS="stream features distributed tests_new" END=585 bash bench/gpu_session.sh
set -u
parts=" ${PARTS:-floor frame viewer compile drr skip tests} "
want() { [[ $parts == *" $1 "* ]]; }
end=${END:-585}  # seconds: when the call must be done (pass END=... with a shorter timeout_s)
site=/root/site
if [ ! -f $site/.installed ]; then
  # warp-lang + vtk as one .tar.xz in parts (bench/pack_wheels.sh), or the split wheels of stage_wheels.sh
  if ls /root/parts/big.tar.xz.part00 >/dev/null 2>&1; then
    mkdir -p $site
    cat /root/parts/big.tar.xz.part* | python3 -c "import sys, tarfile; \
tarfile.open(fileobj=sys.stdin.buffer, mode='r|xz').extractall(sys.argv[1], filter='fully_trusted')" $site \
      || { echo "broken big.tar.xz: a part is missing (the machine went cold?)"; exit 3; }
    touch $site/.installed
  else
    bash .whl/install_on_device.sh || exit 3
  fi
fi
# The small wheels come in this call's tree, or were sent ahead beside the parts (cp -r .whl/small /root/parts/).
shopt -s nullglob
wheels=(.whl/small/*.whl .whl/viewer/*.whl /root/parts/small/*.whl /root/parts/viewer/*.whl)
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target $site "${wheels[@]}"
for deb in .whl/small/gl/*.deb /root/parts/small/gl/*.deb; do dpkg -x "$deb" /; done
ldconfig
export VK_DRIVER_FILES=/usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json
export PYTHONPATH=$site:$PWD PYTHONUNBUFFERED=1
# The commit measured is the one bench.stage_data recorded: the device's .git (if any) is not this tree's.
[ -f .bench-data/git.json ] && export WARPVOL_BENCH_GIT=$PWD/.bench-data/git.json
# cap SECONDS: at most $1 seconds, and never past END (each part gets what is left, a short call still ends)
cap() { local left=$((end - SECONDS - 5)); [ "$left" -lt "$1" ] && echo $((left > 1 ? left : 1)) || echo "$1"; }
python3 -c "import warp, trame; print('warp', warp.__version__)"
python3 -c "import vtk, pyvista; print('vtk', vtk.vtkVersion.GetVTKVersion())" || echo "no vtk: PyVista is not compared"
nvidia-smi --query-gpu=name,driver_version,memory.total,clocks.max.sm --format=csv,noheader
# The card's floors (issue #17): texture-sample rate of coherent rays, uint8 1024² read-back.
want floor && mkdir -p "$OUT/floor" && timeout $(cap 60) python3 -m bench.bench_texture --device cuda:0 --out "$OUT/floor"
# Nsight Compute on the phantom's march (ct-skin, 1024², skip auto then none), baseline and current, with line info:
# sections, instruction counts, and the source view (stalls per line) as CSV.
ncu_march() {  # $1: name, then the worker's environment
  local name=$1; shift
  env "$@" timeout $(cap 150) ncu --kernel-name regex:march --launch-count 4 --section SpeedOfLight --section Occupancy \
    --section LaunchStats --section WarpStateStats --section SourceCounters --section ComputeWorkloadAnalysis \
    --metrics smsp__inst_executed.sum,smsp__thread_inst_executed.sum --import-source yes -f -o "/root/ncu_$name" \
    python3 -m bench.bench_march --worker --ncu --variant "ncu_$name" --device cuda:0 --data .bench-data \
    --out "$OUT/march" --images /root/march-images > "$OUT/march/ncu_${name}_run.txt" 2>&1
  ncu -i "/root/ncu_$name.ncu-rep" --page details > "$OUT/march/ncu_${name}_details.txt" 2>&1
  ncu -i "/root/ncu_$name.ncu-rep" --page source --csv --print-source cuda 2>&1 | gzip > "$OUT/march/ncu_${name}_source.csv.gz"
  grep -E "march_kernel|Registers Per|Achieved Occ|Active Threads Per|inst_executed|Duration|Warp Cycles Per Issued" \
    "$OUT/march/ncu_${name}_details.txt" | head -40
}
if want ncu; then
  mkdir -p "$OUT/march"
  [ -d .baseline/warpvol ] && ncu_march baseline WARPVOL_BENCH_IMPORT=$PWD/.baseline
  ncu_march current
  python3 -m bench.ncu_summary "$OUT/march"
fi
# The march per skip mode and scene, ad0571d (.baseline, bench/README.md) against the variants of the
# rework's knobs (issue #28): GPU ms, samples / lookups / steps per ray, images against the baseline.
want march && mkdir -p "$OUT/march" && timeout $(cap 330) python3 -m bench.bench_march --device cuda:0 --data .bench-data \
    --out "$OUT/march" --images /root/march-images $([ -d .baseline/warpvol ] && echo --baseline .baseline) ${MARCH_VARIANTS:+--variants $MARCH_VARIANTS} \
    | tail -60
# uint8 / float32 frames to the host, render_many, host work per frame, checks, PyVista: one JSON.
want frame && timeout $(cap 150) python3 -m bench.run_gpu --device cuda:0 --data .bench-data --out "$OUT" --only "frame phantom512"
mkdir -p "$OUT/viewer" "$OUT/skip"
# Viewer latencies through its own handlers (scripted drag, still frame, TF edit).
want viewer && timeout $(cap 100) python3 -m bench.bench_viewer --device cuda:0 --scene phantom512 --data .bench-data --size 1024 \
    --out "$OUT/viewer" | grep -v '^ '
# Compile stalls with an empty kernel cache: cold start, first use with and without the idle warm-up (#19).
want compile && timeout $(cap 100) python3 -m bench.bench_compile --device cuda:0 --out "$OUT/viewer" | tail -12
# DRR forward and forward + backward (pose), batch 1 and 8, 512² of the phantom (issue #24; DiffDRR is not
# staged: its torchvision/timm/torchio stack must match the machine's torch, so its rows say why they are absent).
want drr && mkdir -p "$OUT/drr" && timeout $(cap 60) python3 -m bench.bench_drr --device cuda:0 --data .bench-data --out "$OUT/drr" | tail -12
# The same DRR rows for the baseline (.baseline, bench/__init__.py), on the same card.
want drr_baseline && [ -d .baseline/warpvol ] && mkdir -p "$OUT/drr_baseline" && WARPVOL_BENCH_IMPORT=$PWD/.baseline \
    timeout $(cap 60) python3 -m bench.bench_drr --device cuda:0 --data .bench-data --out "$OUT/drr_baseline" | tail -12
# Skip modes x block sizes (phantom ct-bone/ct-skin, embryo, engine) and the skip-map rebuild.
want skip && timeout $(cap $((end - 85 - SECONDS))) python3 -m bench.run_gpu --device cuda:0 --data .bench-data --out "$OUT/skip" \
    --deadline $((end - 165 - SECONDS)) --only "skip phantom512" "rebuild" "skip embryo" "skip engine"
# Streamed OME-Zarr (issue #20): a 1024³ uint16 store written on the device's disk, pool 2 GiB, 1024².
want stream && mkdir -p "$OUT/stream" && timeout $(cap 240) python3 -m bench.bench_stream --device cuda:0 \
    --only uint16 --tmp /root/stream-tmp --out "$OUT/stream" | tail -15
# The Dask path against one Renderer on one GPU (issue #21): 1 worker, sort-last with 1 and 2 slabs.
want distributed && mkdir -p "$OUT/distributed" && timeout $(cap 120) python3 -m bench.bench_distributed \
    --device cuda:0 --size 256 --image 1024 --workers 1 --out "$OUT/distributed" | tail -12
# Clip planes, crop boxes and meshes against the plain frame (issue #23), phantom, 1024².
want scene && mkdir -p "$OUT/scene" && timeout $(cap 150) python3 -m bench.bench_scene --device cuda:0 --data .bench-data \
    --out "$OUT/scene" --frames 10 | tail -14
# What each feature costs on the phantom at 1024² (bench_features: shading, isosurface, MIP, ...).
want features && timeout $(cap 120) python3 -m bench.run_gpu --device cuda:0 --data .bench-data --out "$OUT" \
    --only "features"
# The same feature table for the baseline (.baseline), on the same card: before/after.
want features_baseline && [ -d .baseline/warpvol ] && mkdir -p "$OUT/baseline" && WARPVOL_BENCH_IMPORT=$PWD/.baseline \
    timeout $(cap 120) python3 -m bench.run_gpu --device cuda:0 --data .bench-data --out "$OUT/baseline" --only "features"
# The per-device tests on cuda:0 with what is left of the call (the machine has pytest and scipy).
want tests && timeout $(cap $((end - SECONDS))) python3 -m pytest -q -p no:cacheprovider -k cuda tests/test_frames.py \
    tests/test_render.py tests/test_shading.py tests/test_skip_render.py tests/test_skipmaps.py > "$OUT/pytest_cuda.txt" 2>&1
# Every test file's cuda:0 cases (new code first runs on a GPU here), with what is left.
want tests_all && timeout $(cap $((end - SECONDS))) python3 -m pytest -q -p no:cacheprovider -k cuda tests/ \
    --ignore=tests/test_viewer_browser.py --continue-on-collection-errors > "$OUT/pytest_cuda.txt" 2>&1
tail -5 "$OUT/pytest_cuda.txt" 2>/dev/null
# The device tool returns at most 8 files of at most 16 MiB: everything goes back as one archive, the
# large files left out (reports and images stay on the machine; the archive says what it dropped).
find "$OUT" -type f -size +4M -print -delete
(cd "$OUT" && tar czf /root/results.tgz . && find . -mindepth 1 -delete && mv /root/results.tgz .)
ls -la "$OUT"
