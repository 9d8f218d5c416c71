"""The `sprayarm` command."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Entry point of the `sprayarm` console command."""
    parser = argparse.ArgumentParser(prog="sprayarm", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("demo", help="headless demo: follow a path along a tunnel wall (null-space method)")
    sub.add_parser("bench", help="benchmark suite: kernels against the anchors, one table")
    args = parser.parse_args(argv)
    if args.command == "demo":
        from sprayarm.sim.demo import main as demo

        return demo()
    if args.command == "bench":
        from sprayarm.sim.bench import main as bench

        return bench()
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
