#!/usr/bin/env bash
# Installs the Debian 12 packages the cell server uses, and buf (for `buf lint`) from npm into
# the project-local folder .tools/ (git ignores it). Idempotent: when everything is present it
# changes nothing and prints one line. Run as root (or through sudo) on a fresh Debian 12 machine.
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)

# One package per line; keep this list the single source of what the project needs.
packages=(
  build-essential cmake pkg-config git
  # gRPC and Protobuf (C++), the protoc plug-ins, and the standard gRPC protos (health, reflection)
  libgrpc++-dev libgrpc-dev libprotobuf-dev protobuf-compiler protobuf-compiler-grpc grpc-proto
  # maths, geometry, vision
  libeigen3-dev libpcl-dev libopencv-dev
  # mock cell: ray casting (Embree 3; mesh files are read by our own loaders)
  libembree-dev
  # logging, configuration, command lines, storage
  libspdlog-dev libfmt-dev libtomlplusplus-dev libcli11-dev libsqlite3-dev libsqlitecpp-dev sqlite3
  # the edge models' stored form (JSON)
  libjsoncpp-dev
  # tests and benchmarks
  libgtest-dev libgmock-dev libbenchmark-dev
  # the peers bench_icp measures the registration against (PCL is above)
  libopen3d-dev
  # Python client
  python3 python3-grpcio python3-protobuf python3-pytest python3-matplotlib
  # lint
  clang-format clang-tidy
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if ! command -v npm >/dev/null 2>&1; then
  missing+=(npm)
fi

SUDO=""
if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi

if [ ${#missing[@]} -gt 0 ]; then
  echo "install-deps: installing ${#missing[@]} Debian packages: ${missing[*]}"
  # Package lists are needed on a fresh machine (they are empty there) and after a day.
  if [ -z "$(ls -A /var/lib/apt/lists 2>/dev/null | grep -v -e lock -e partial)" ] ||
     [ -n "$(find /var/lib/apt/lists -maxdepth 0 -mmin +1440)" ]; then
    $SUDO apt-get update
  fi
  if ! DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"; then
    $SUDO apt-get update
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y --no-install-recommends "${missing[@]}"
  fi
fi

buf_version=1.76.0
buf="$here/.tools/node_modules/.bin/buf"
if [ ! -x "$buf" ] || ! "$buf" --version 2>/dev/null | grep -qx "$buf_version"; then
  echo "install-deps: installing buf $buf_version into .tools/"
  mkdir -p "$here/.tools"
  npm install --prefix "$here/.tools" --no-audit --no-fund --silent "@bufbuild/buf@$buf_version"
fi

echo "install-deps: all dependencies present"
