"""The ``cubix-mission`` command (composition root)."""

from __future__ import annotations

import argparse
import sys

from cubix_mission import __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cubix-mission", description=__doc__)
    parser.add_argument("--version", action="version", version=f"cubix-mission {__version__}")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    parser.parse_args(argv)
    parser.print_help()
    return 0


if __name__ == "__main__":
    sys.exit(main())
