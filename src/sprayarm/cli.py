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
    args, extra = parser.parse_known_args(argv)
    if args.command == "bench":  # the suite parses its own options (--quick, --json)
        from sprayarm.sim.bench import main as bench

        return bench(extra)
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    if args.command == "demo":
        from sprayarm.sim.demo import main as demo

        return demo()
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
