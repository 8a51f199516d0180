"""``python -m maglev_bringup.cli <command> [args]``: the dispatcher behind ``./maglev``.

Commands are the modules of :mod:`maglev_bringup.commands` (see its docstring
for the protocol) and those other packages register in the entry-point group
``maglev.commands`` (``name = module``: the benchmarks' ``bench``, ``faults`` and
``soak`` in ``maglev_bench``, which depends on this package). Only the chosen command's module is imported to run it, so
one broken command does not break the others; listing the commands imports
them all to read their ``HELP``.
"""

import argparse
import importlib
import importlib.metadata
import pkgutil
import sys

from maglev_bringup import commands

# Handled by tools/bootstrap.py before this module runs; listed for the help text.
WORKSPACE_COMMANDS = {
    'setup': 'create .venv and build the changed packages (every command does it first)',
    'build': 'same as setup',
    'test': 'run the tests: ./maglev test [pytest arguments]',
    'env': 'print `export` lines of the run environment, for `eval "$(./maglev env)"`',
    'lock': 're-resolve tools/requirements.in into the lock tools/requirements.txt',
}


#: the entry-point group of the commands other packages provide
ENTRY_POINT_GROUP = 'maglev.commands'


def _registered() -> dict:
    """Command name -> module of the commands registered by other packages."""
    return {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def command_names() -> list:
    """Names of the command modules, sorted."""
    return sorted({info.name for info in pkgutil.iter_modules(commands.__path__)
                   if not info.name.startswith('_')} | set(_registered()))


def load(name: str):
    """Import the module of command `name`."""
    return importlib.import_module(_registered().get(name) or f'{commands.__name__}.{name}')


def command_help(name: str) -> str:
    """The HELP line of a command, or why it cannot be imported."""
    try:
        return load(name).HELP
    except Exception as error:  # a broken command must not hide the others
        return f'(cannot be loaded: {type(error).__name__}: {error})'


def usage() -> str:
    rows = [(name, command_help(name)) for name in command_names()]
    width = max(len(name) for name in [*WORKSPACE_COMMANDS, *(name for name, _ in rows)])

    def table(items):
        return '\n'.join(f'  {name:<{width}}  {text}' for name, text in items) or '  (none yet)'

    return ('usage: ./maglev <command> [arguments]   (./maglev <command> --help for its options)\n'
            f'\ncommands:\n{table(rows)}\n'
            f'\nworkspace commands:\n{table(WORKSPACE_COMMANDS.items())}')


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in command_names():
        print(f"maglev: unknown command '{name}'\n\n{usage()}", file=sys.stderr)
        return 2
    module = load(name)
    parser = argparse.ArgumentParser(prog=f'maglev {name}', description=module.HELP)
    module.add_arguments(parser)
    try:
        return module.run(parser.parse_args(rest))
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
