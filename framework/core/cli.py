"""The two ways a command joins the ``dcvla`` tree: :func:`add_command` (a leaf) and :func:`add_group`.

Each area's ``cli`` module exposes one ``add_<name>_command(parent)`` per command it owns, where
``parent`` is the sub-parsers action of the group it goes under (the top level or, e.g., ``data``); a
command with subcommands makes its own group with :func:`add_group` and adds them there.
``framework/cli.py`` builds the tree from those functions and makes the groups shared by several areas.

Help text is plain text (argparse prints it as is): no reStructuredText markup.
"""

from __future__ import annotations

import argparse

SubParsers = argparse._SubParsersAction  # what add_subparsers() returns; parent of every command


def add_command(
    parent: SubParsers,
    name: str,
    help: str,
    description: str | None = None,
    aliases: tuple[str, ...] = (),
) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` to ``parent``; returns its parser, for its arguments.

    Args:
        parent: The group's sub-parsers.
        name: The command's name.
        help: One line, shown in the group's list of commands.
        description: The top of the command's own ``--help`` (default: ``help``).
        aliases: Other names of the same command.
    """
    return parent.add_parser(name, help=help, description=description or help, aliases=list(aliases))


def add_group(
    parent: SubParsers,
    name: str,
    help: str,
    dest: str,
    description: str | None = None,
    metavar: str = "COMMAND",
) -> SubParsers:
    """Add the command group ``name`` (one of its subcommands is required); returns its sub-parsers.

    Args:
        parent: The sub-parsers the group goes under.
        name: The group's name.
        help: One line, shown in the parent's list of commands.
        dest: Namespace attribute that receives the chosen subcommand's name.
        description: The top of the group's own ``--help`` (default: ``help``).
        metavar: How usage lines name the subcommand.
    """
    parser = add_command(parent, name, help, description)
    return parser.add_subparsers(dest=dest, required=True, metavar=metavar)
