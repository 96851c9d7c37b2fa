"""The command line: the only layer that knows files, terminals and exit codes."""

from pamcert.cli.app import main

__all__ = ["main"]
