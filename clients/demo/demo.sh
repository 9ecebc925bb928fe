#!/usr/bin/env bash
# The main job, scripted: start cell-server on a free loopback port with a fresh data directory,
# call it with cellctl, and shut it down cleanly with SIGTERM.
# Usage: clients/demo/demo.sh [build-dir]   (make demo runs it after building)
set -euo pipefail
build=$(cd "${1:-build}" && pwd)
server="$build/server/cell-server"
cellctl="$build/clients/cellctl/cellctl"
work=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT

echo "== starting cell-server (data in $work/var)"
"$server" --listen 127.0.0.1:0 --data-dir "$work/var" --ready-file "$work/address" &
pid=$!
for _ in $(seq 1 100); do
  [ -s "$work/address" ] && break
  kill -0 "$pid" 2>/dev/null || { echo "demo: cell-server exited early" >&2; exit 1; }
  sleep 0.1
done
[ -s "$work/address" ] || { echo "demo: cell-server did not become ready in 10 s" >&2; exit 1; }
export CELLCTL_ADDRESS=$(cat "$work/address")
echo "== cell-server is listening on $CELLCTL_ADDRESS"

echo "== cellctl health"
"$cellctl" health
echo "== cellctl info"
"$cellctl" info
echo "== cellctl state"
"$cellctl" state
echo "== cellctl backup (a long-running operation), then ops wait"
op=$("$cellctl" --json backup --id demo-backup | sed -n 's/^ *"name": "\(operations\/[^"]*\)".*/\1/p' | head -n 1)
"$cellctl" ops wait "$op" --for-s 30
echo "== cellctl ops list"
"$cellctl" ops list

echo "== stopping cell-server (SIGTERM)"
kill -TERM "$pid"
status=0
wait "$pid" || status=$?
if [ "$status" != 0 ]; then
  echo "demo: cell-server exited with status $status" >&2
  exit 1
fi
echo "== cell-server stopped cleanly (exit 0)"
