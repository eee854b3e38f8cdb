"""``deixis bench``: run the benchmarks in ``backend/bench`` and print their figures."""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import time

from backend import bench

NAME = "bench"
HELP = "run the performance benchmarks and print their figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``deixis bench``."""
    names = [i.name for i in pkgutil.iter_modules(bench.__path__) if not i.name.startswith("_")]
    parser.add_argument("--only", action="append", choices=sorted(names), help="run only these")
    parser.add_argument("--quick", action="store_true", help="smaller sizes, for a smoke test")
    parser.add_argument(
        "--json", dest="json_out", metavar="FILE", help="also write the figures as JSON"
    )


def run(args: argparse.Namespace) -> int:
    """Run each benchmark module's ``run(quick)``; each prints and returns its figures."""
    results = {}
    for info in sorted(pkgutil.iter_modules(bench.__path__), key=lambda i: i.name):
        if info.name.startswith("_") or (args.only and info.name not in args.only):
            continue
        module = importlib.import_module(f"{bench.__name__}.{info.name}")
        print(f"== {info.name}: {module.__doc__.strip().splitlines()[0] if module.__doc__ else ''}")
        start = time.perf_counter()
        results[info.name] = module.run(quick=args.quick)
        print(f"   ({time.perf_counter() - start:.1f} s)\n")
    if args.json_out:
        with open(args.json_out, "w", encoding="utf-8") as f:
            json.dump(results, f, indent=2)
    return 0
