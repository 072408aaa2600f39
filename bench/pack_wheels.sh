#!/usr/bin/env bash
# Re-packs the two big wheels that ../shared/device/stage_wheels.sh split (warp-lang, vtk) as ONE
# .tar.xz of their unpacked files, split into parts that fill a device call: 3 calls instead of 6
# (xz takes ~290 MB of wheels to ~175 MB). bench/gpu_session.sh joins and unpacks them.
# warp-clang.so (Warp's CPU JIT) is left out: the GPU run launches no CPU kernels, Warp starts
# without it (wp.is_cpu_available() is False, CPU arrays still work), and without it 3 parts suffice.
# Run from the project root after stage_wheels.sh; it takes a few minutes on two cores.
# Arguments, if any, are wheel-name prefixes to keep (`warp_lang` alone gives 2 parts, no PyVista).
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for first in .whl/parts/*.whl.part00; do
  name=$(basename "${first%.part00}")
  keep=$#
  for prefix in "$@"; do [[ $name == "$prefix"* ]] && keep=0; done
  [ "$keep" -eq 0 ] || continue
  whl=$tmp/$name
  cat "${first%.part00}".part* > "$whl"
  python3 -c "import sys, zipfile; z = zipfile.ZipFile(sys.argv[1]); z.testzip(); \
z.extractall(sys.argv[2], [n for n in z.namelist() if not n.startswith(('warp/examples/', 'warp/tests/', 'warp/bin/warp-clang'))])" \
    "$whl" "$tmp/site"
  rm "$whl"
done
mkdir -p .whl/big
rm -f .whl/big/*
# A part and the tracked tree (~4 MB) must fit one call's 64 MiB.
tar cf - -C "$tmp/site" . | xz -T0 -6 | split -b 59M -d - .whl/big/big.tar.xz.part
ls -l .whl/big
for p in .whl/big/*; do
  echo "  run  carry=[\"$p\"]  command='mkdir -p /root/parts && cp $p /root/parts/'"
done
