"""Subcommands of ``./maglev``, one module each: ``./maglev <name>`` runs
``maglev_bringup.commands.<name>``.

A command module exposes:

``HELP``
    one line, shown in the command list;
``add_arguments(parser)``
    adds its options to an ``argparse.ArgumentParser``;
``run(args) -> int``
    does the work with the parsed arguments and returns the exit status.

Modules whose name starts with ``_`` are private helpers, not commands.
A new module is found by ``maglev_bringup.cli`` without registration.
"""
