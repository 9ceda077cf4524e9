"""The ``mts`` subcommands: one module each, with ``add_parser(subparsers)`` and ``main(args)``."""
