"""`python -m sprayarm.station [--host H] [--port P] [--out DIR] [--token KEY] [--replay DB]`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sprayarm.errors import SprayarmError
from sprayarm.station.app import run_station


def main(argv: list[str] | None = None) -> int:
    """The station's own command line (the same options as `sprayarm demo`)."""
    parser = argparse.ArgumentParser(prog="python -m sprayarm.station", description="the operator station")
    parser.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8080, help="port of the page (default 8080)")
    parser.add_argument("--out", type=Path, default=Path("station-out"), help="folder of the protocol")
    parser.add_argument("--token", default=None, help="access key; required for a host other than loopback")
    parser.add_argument("--replay", type=Path, default=None, help="a protocol database to replay")
    args = parser.parse_args(argv)
    try:
        return run_station(args.host, args.port, args.out, args.token, args.replay)
    except SprayarmError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
