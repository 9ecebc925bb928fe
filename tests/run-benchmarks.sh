#!/usr/bin/env bash
# Runs every Google Benchmark executable (bench_*) of the build and writes one JSON file each to
# out/bench/. Benchmarks compare against a named peer in the same run; their ratios are counters.
set -euo pipefail
build=${1:-build}
out=out/bench
mkdir -p "$out"
found=0
for exe in $(find "$build" -type f -name 'bench_*' -perm -u+x | sort); do
  name=$(basename "$exe")
  found=1
  echo "== $name -> $out/$name.json"
  "$exe" --benchmark_out="$out/$name.json" --benchmark_out_format=json
done
if [ "$found" = 0 ]; then
  echo "bench: no bench_* executables under $build" >&2
  exit 1
fi
