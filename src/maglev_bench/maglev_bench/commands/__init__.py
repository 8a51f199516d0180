"""The ``./maglev`` commands of the benchmarks: ``bench``, ``faults``, ``soak``.

Each module follows the protocol of :mod:`maglev_bringup.commands` (``HELP``,
``add_arguments``, ``run``); they are registered in the entry-point group
``maglev.commands`` (setup.py), where :mod:`maglev_bringup.cli` finds them: the
benchmarks depend on the graph's bring-up, not the other way round.
"""
