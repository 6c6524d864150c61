"""The `dynaflow` subcommands: one module per feature, each exposing register(subparsers, bench) (see cli.COMMAND_MODULES)."""
