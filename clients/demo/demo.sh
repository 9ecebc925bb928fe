#!/usr/bin/env bash
# The main job, scripted: start cell-server on a free loopback port with a fresh data directory,
# call it with cellctl, and shut it down cleanly with SIGTERM. Every cellctl command that moves
# the robot takes the cell's control lease for as long as it runs (as client "demo.sh"); cell-demo
# holds its own for the sweeps.
# Usage: clients/demo/demo.sh [build-dir]   (make demo runs it after building)
set -euo pipefail
build=$(cd "${1:-build}" && pwd)
server="$build/server/app/cell-server"
cellctl="$build/clients/cellctl/cellctl"
work=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$work"' EXIT

echo "== starting cell-server (data in $work/var)"
here=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
"$server" --listen 127.0.0.1:0 --data-dir "$work/var" --ready-file "$work/address" \
  --mock-cell-config "$here/deploy/mock-cell.toml" &
pid=$!
for _ in $(seq 1 100); do
  [ -s "$work/address" ] && break
  kill -0 "$pid" 2>/dev/null || { echo "demo: cell-server exited early" >&2; exit 1; }
  sleep 0.1
done
[ -s "$work/address" ] || { echo "demo: cell-server did not become ready in 10 s" >&2; exit 1; }
export CELLCTL_ADDRESS=$(cat "$work/address")
lease=(--client-name demo.sh)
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

echo "== cellctl robot state (what the controller reports: nominal kinematics)"
"$cellctl" robot state
echo "== cellctl robot move: a joint move, then a 40 mm straight line of the tool"
"$cellctl" "${lease[@]}" robot move --joints-deg 0,20,100,0,60,0 --speed-fraction 0.5
pose=$("$cellctl" --json robot state | /usr/bin/python3 -c '
import json, sys
p = json.load(sys.stdin)["state"]["baseToolPose"]
x, o = p["position"], p["orientation"]
print(",".join(str(v) for v in (x.get("xMm", 0), x.get("yMm", 0) - 40, x.get("zMm", 0),
                                 o.get("w", 0), o.get("x", 0), o.get("y", 0), o.get("z", 0))))')
"$cellctl" "${lease[@]}" robot move --pose "$pose" --linear --speed-mm-per-s 100
echo "== cellctl robot move to an unreachable pose: refused before any motion"
"$cellctl" "${lease[@]}" robot move --pose 2000,0,0,1,0,0,0 || echo "(refused, exit $?)"
echo "== cellctl lease status (each move held the control lease while it ran, then released it)"
"$cellctl" lease status
echo "== cellctl sim truth (mock cell only: where the arm really is)"
"$cellctl" sim truth

echo "== cellctl sim sensors (mock cell only: true mountings, cameras, part and ball)"
"$cellctl" sim sensors
echo "== cell-demo: sweep the scanner over the part's edge and the ball, grab the cameras (into out/)"
"$build/clients/demo/cell-demo" --address "$CELLCTL_ADDRESS" --out "$here/out"
echo "== cellctl scanner profile (the latest profile: the end of the ball sweep, past the ball)"
"$cellctl" scanner profile

echo "== stopping cell-server (SIGTERM)"
kill -TERM "$pid"
status=0
wait "$pid" || status=$?
if [ "$status" != 0 ]; then
  echo "demo: cell-server exited with status $status" >&2
  exit 1
fi
echo "== cell-server stopped cleanly (exit 0)"
