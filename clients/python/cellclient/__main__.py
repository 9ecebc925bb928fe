"""``python3 -m cellclient [--address A] [--json] {info,state,health}``: a tiny CLI.

Exit status as with cellctl: 0 ok, 1 server error, 3 server unreachable.
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import List, Optional

import grpc
from google.protobuf import json_format

from .client import DEFAULT_ADDRESS, CellClient
from .errors import CellError


def main(argv: Optional[List[str]] = None) -> int:
    """Runs the CLI with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python3 -m cellclient", description=__doc__)
    parser.add_argument(
        "--address",
        default=os.environ.get("CELLCTL_ADDRESS", DEFAULT_ADDRESS),
        help="server host:port (default: $CELLCTL_ADDRESS or %(default)s)",
    )
    parser.add_argument("--json", action="store_true", help="print proto3 JSON")
    parser.add_argument("--timeout-s", type=float, default=10.0, help="deadline of each call")
    parser.add_argument("command", choices=["info", "state", "health"])
    args = parser.parse_args(argv)

    try:
        with CellClient(args.address, timeout_s=args.timeout_s) as cell:
            if args.command == "health":
                status = cell.health()
                print(status)
                return 0 if status == "SERVING" else 1
            message = cell.get_cell_info() if args.command == "info" else cell.get_cell_state()
    except CellError as exc:
        print(f"cellclient: {exc}", file=sys.stderr)
        return 3 if exc.code == grpc.StatusCode.UNAVAILABLE else 1
    if args.json:
        print(json_format.MessageToJson(message))
    else:
        print(message, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
