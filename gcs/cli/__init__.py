"""The command line: ``gcs battery fit | run | sim | demo | experiment``. Each subcommand module
registers itself with ``add_parser(subparsers)``; ``main`` assembles them. The top floor:
may import every other package."""
