"""Run every benchmark module and print one table (and optionally JSON)."""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pkgutil
import platform
import sys
import time
from pathlib import Path


def _machine() -> dict:
    versions = {}
    for name in ("numpy", "osqp", "pinocchio", "cv2", "mcap", "pymunk"):
        try:
            mod = importlib.import_module(name)
            versions[name] = getattr(mod, "__version__", "?")
        except Exception:  # noqa: BLE001 - report what is there
            versions[name] = "missing"
    return {
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "versions": versions,
        "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _fmt(row: dict) -> str:
    if "median_us" in row:
        val = f"{row['median_us']:10.1f} us  p99 {row.get('p99_us', float('nan')):9.1f} us"
    else:
        val = f"{row.get('value', float('nan')):12.4g} {row.get('unit', '')}"
    goal = f"  goal: {row['goal']}" if row.get("goal") else ""
    note = f"  ({row['note']})" if row.get("note") else ""
    return f"{row['name']:<40} {val}{goal}{note}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks")
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--json", type=Path, help="write results to this JSON file")
    parser.add_argument("--only", help="run only modules whose name contains this")
    args = parser.parse_args(argv)
    here = Path(__file__).parent
    results = []
    print(f"{'benchmark':<40} result")
    for info in sorted(pkgutil.iter_modules([str(here)]), key=lambda m: m.name):
        if not info.name.startswith("bench_") or (args.only and args.only not in info.name):
            continue
        module = importlib.import_module(f"benchmarks.{info.name}")
        try:
            rows = module.run(quick=args.quick)
        except Exception as e:  # noqa: BLE001 - one failing benchmark must not hide the rest
            rows = [{"name": info.name, "value": float("nan"), "unit": "", "note": f"failed: {e}"}]
        for row in rows:
            print(_fmt(row), flush=True)
            results.append(row)
    if args.json:
        args.json.write_text(json.dumps({"machine": _machine(), "results": results}, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
