"""The `dynaflow` command. Each feature module registers its own subcommands (see COMMAND_MODULES)."""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import check_output_file, check_output_folder

# Modules exposing register(subparsers, bench): `subparsers` for top-level commands, `bench` for
# `dynaflow bench WHAT`. Each subcommand sets `func(args) -> int | None`.
COMMAND_MODULES = (
    "dynaflow_drake.commands.physics",
    "dynaflow_drake.commands.composition",
    "dynaflow_drake.commands.data",
    "dynaflow_drake.commands.mocap",
    "dynaflow_drake.commands.expert",
    "dynaflow_drake.commands.flow",
    "dynaflow_drake.commands.eval",
    "dynaflow_drake.commands.hardware",
    "dynaflow_drake.commands.montecarlo",
    "dynaflow_drake.commands.sim2sim",
    "dynaflow_drake.commands.benchmark",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="dynaflow", description="DynaFlow for the Unitree Go1: physics, data, training, Drake scenarios.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    bench = subparsers.add_parser("bench", help="benchmarks (print figures)")
    bench_subparsers = bench.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers, bench_subparsers)
    return parser


MAX_ERROR_CHARS = 2000  # a message that quotes more than this is cut (each loader already bounds what it quotes)


def one_line(message: str) -> str:
    """An error message as one line of at most MAX_ERROR_CHARS characters."""
    message = " ".join(message.split("\n"))
    return message if len(message) <= MAX_ERROR_CHARS else f"{message[:MAX_ERROR_CHARS]}... ({len(message):,} characters)"


FILE_SUFFIXES = (".npz", ".json")  # an --out ending in one of these names a file (a dataset, a report), else a folder


def check_output(out: Path, key: str = "--out") -> None:
    """Every command's --out, checked before the command starts (io.check_output_file / check_output_folder)."""
    (check_output_file if out.suffix in FILE_SUFFIXES else check_output_folder)(out, key)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        if getattr(args, "out", None) is not None:
            check_output(Path(args.out))
        return int(args.func(args) or 0)
    except UserInputError as e:
        print(f"dynaflow: error: {one_line(str(e))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dynaflow: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
