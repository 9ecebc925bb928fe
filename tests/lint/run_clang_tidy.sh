#!/usr/bin/env bash
# clang-tidy over the project's own sources (server, storage, drivers, clients; the tests are left
# out for time) with the repository's .clang-tidy. Fails on any diagnostic. Usage:
#   run_clang_tidy.sh SOURCE_DIR BUILD_DIR [PATHSPEC...]
# BUILD_DIR must hold compile_commands.json (CMAKE_EXPORT_COMPILE_COMMANDS) and a finished build
# (the generated protobuf headers). PATHSPECs narrow the files (git pathspecs, e.g. 'server/*').
set -uo pipefail
src=$1
build=$2
shift 2
specs=("$@")
[ ${#specs[@]} -gt 0 ] || specs=('server/*.cpp' 'storage/*.cpp' 'drivers/*.cpp' 'clients/*.cpp')
cd "$src" || exit 2
mapfile -t files < <(git ls-files --cached --others --exclude-standard -- "${specs[@]}" \
  | grep '\.cpp$' | sort)
log=$(mktemp)
trap 'rm -f "$log"' EXIT
run-clang-tidy -quiet -p "$build" -j "$(nproc)" -extra-arg=-Wno-unknown-warning-option \
  "${files[@]/#/$src/}" 2>&1 | sed 's/\x1b\[[0-9;]*m//g' >"$log"
grep -E '(warning|error):' -A3 "$log"
count=$(grep -cE '(warning|error):' "$log")
echo "clang-tidy: ${#files[@]} files, $count diagnostic(s)"
[ "$count" -eq 0 ]
