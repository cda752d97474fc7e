"""``dcvla methods`` and ``dcvla validate``: the registered methods and the experiment files."""

from __future__ import annotations

import argparse
import json
import sys

from framework.core.cli import SubParsers, add_command
from framework.core.errors import InvalidInputError


def _cmd_methods(args: argparse.Namespace) -> int:
    from framework.core.registry import METHODS

    names = METHODS.names(args.pattern)
    if args.json:
        print(json.dumps([{"name": n, "config": METHODS.origin(n)} for n in names], indent=2))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table("method", "config class", "summary", title="registered methods")
    for name in names:
        cls = METHODS.get(name)
        summary = (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""
        table.add_row(name, METHODS.origin(name), summary)
    Console().print(table)
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from framework.config.loader import validate_paths

    results = validate_paths(args.paths)
    failures = 0
    for source, outcome in results:
        if isinstance(outcome, Exception):
            failures += 1
            print(f"INVALID {outcome}", file=sys.stderr)
            continue
        if not outcome:
            print(f"ok      {source}: partial base (merged into the files that name it; not a run)")
            continue
        print(f"ok      {source}: {len(outcome)} run(s)")
        for run in outcome:
            print(f"          {run.name}")
    if not results:
        raise InvalidInputError(f"no experiment files (*.yaml, *.yml) found under {' '.join(args.paths)}")
    if failures:
        print(f"{failures} of {len(results)} experiment file(s) are invalid", file=sys.stderr)
        return 2
    return 0


def add_methods_command(parent: SubParsers) -> None:
    """``dcvla methods [PATTERN]``."""
    p = add_command(
        parent, "methods", help="list registered methods (built-in and dcvla.methods entry points)"
    )
    p.add_argument("pattern", nargs="?", default="*", help="fnmatch pattern, e.g. 'vid*'")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=_cmd_methods)


def add_validate_command(parent: SubParsers) -> None:
    """``dcvla validate PATH ...``."""
    p = add_command(
        parent, "validate", help="validate experiment files, expand grids, list runs (trains nothing)"
    )
    p.add_argument("paths", nargs="+", help="experiment files or directories (searched recursively)")
    p.set_defaults(func=_cmd_validate)
