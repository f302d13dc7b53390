"""Command-line subcommands: one module each, each with ``register(subparsers)``.

A command module parses its arguments, calls the library, prints; it contains
no physics. ``run(args) -> int`` returns the exit code; user errors are raised
as :class:`~workbench.errors.WorkbenchError` and printed by ``workbench.cli``.
"""
