"""Subcommands of the ``resdob`` CLI, one module each (``<name>_cmd``).

Modules import their heavy dependencies inside ``run`` so ``resdob --help``
stays fast.
"""
