#!/usr/bin/env python3
"""The one-way dependency rule of docs/architecture.md, checked on the #include lines.

Usage: check_layering.py [ROOT]   (default: the repository this file is in)
       check_layering.py --self-test

Fails (exit 1), printing file:line and the rule, when
- a gRPC or protobuf header is included below server/api (server/cell, server/mock, the
  procedure folders, drivers/, storage/);
- SQLite (sqlite3.h, SQLiteCpp) is included outside storage/src (and the storage tests, which
  check the files it writes);
- drivers/ or storage/ include anything of server/;
- server/cell or a procedure folder includes the simulator (drivers/sim);
- the mock cell's scene or common parts include the arm's side of drivers/sim.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
from pathlib import Path

INCLUDE = re.compile(r'^\s*#\s*include\s*[<"]([^>"]+)[>"]')
SOURCE_SUFFIXES = {".h", ".hpp", ".cpp", ".cc"}
PROCEDURES = ("server/calibration/", "server/teaching/", "server/localisation/",
              "server/execution/", "server/vision/")
BELOW_API = ("server/cell/", "server/mock/") + PROCEDURES + ("drivers/", "storage/")
GRPC = re.compile(r"^(grpc/|grpcpp/|google/protobuf/|google/rpc/)|\.pb\.h$")
SQLITE = re.compile(r"^(sqlite3\.h|sqlite3ext\.h|SQLiteCpp/)")
SERVER = re.compile(r"^cellsrv/(cell|api|mock|app)/|^server/")
SIM = re.compile(r"^cellsrv/drivers/sim/")
SIM_ARM = re.compile(r"^cellsrv/drivers/sim/(mock_cell|sim_robot|kinematics|trajectory)\.h$")

RULES = [
    ("gRPC/protobuf below server/api", BELOW_API, (), GRPC),
    ("SQLite outside storage/src", ("",), ("storage/src/", "tests/storage/"), SQLITE),
    ("server/ from drivers/ or storage/", ("drivers/", "storage/"), (), SERVER),
    ("drivers/sim from server/cell", ("server/cell/",) + PROCEDURES, (), SIM),
    ("the arm's side of drivers/sim from its scene or common parts",
     ("drivers/sim/scene/", "drivers/sim/common/"), (), SIM_ARM),
]


def source_files(root: Path) -> list[str]:
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root, check=True, capture_output=True,
                             text=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        out = [str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()]
    return sorted(f for f in out if Path(f).suffix in SOURCE_SUFFIXES
                  and not f.startswith(("build", "proto/google/")))


def violations(root: Path) -> list[str]:
    found = []
    for rel in source_files(root):
        try:
            lines = (root / rel).read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            continue
        for number, line in enumerate(lines, 1):
            m = INCLUDE.match(line)
            if not m:
                continue
            header = m.group(1)
            for name, inside, exempt, pattern in RULES:
                if (any(rel.startswith(p) for p in inside)
                        and not any(rel.startswith(p) for p in exempt)
                        and pattern.search(header)):
                    found.append(f"{rel}:{number}: {name}: #include {header}")
    return found


def self_test() -> int:
    """Plants one violation of each rule in a scratch tree and checks each is reported."""
    planted = {
        "server/cell/src/a.cpp": '#include <grpcpp/grpcpp.h>\n',
        "server/api/src/b.cpp": '#include <sqlite3.h>\n',
        "drivers/src/c.cpp": '#include "cellsrv/cell/cell.h"\n',
        "server/cell/src/d.cpp": '#include "cellsrv/drivers/sim/mock_cell.h"\n',
        "drivers/sim/scene/src/e.cpp": '#include "cellsrv/drivers/sim/sim_robot.h"\n',
        "server/api/src/fine.cpp": '#include <grpcpp/grpcpp.h>\n#include "cellsrv/cell/cell.h"\n',
        "storage/src/fine.cpp": '#include <sqlite3.h>\n',
    }
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for rel, text in planted.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            (root / rel).write_text(text)
        found = violations(root)
    expected = {rel for rel in planted if "fine" not in rel}
    reported = {v.split(":", 1)[0] for v in found}
    ok = reported == expected and len(found) == len(expected)
    print("\n".join(found))
    print("self-test", "passed" if ok else f"FAILED: expected {sorted(expected)}")
    return 0 if ok else 1


def main() -> int:
    if sys.argv[1:] == ["--self-test"]:
        return self_test()
    root = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(__file__).resolve().parents[2]
    found = violations(root)
    for v in found:
        print(v)
    print(f"{len(found)} layering violation(s) in {len(source_files(root))} files")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
