"""A click group whose subcommands are imported only when used, so ``--help`` lists
every command without importing torch or rerun."""

from __future__ import annotations

import difflib
import importlib

import click


class LazyGroup(click.Group):
    """A group whose subcommands are imported only when used; help lists them from
    ``commands`` without importing anything."""

    def __init__(self, *args, commands: dict[str, tuple[str, str]], **kwargs):
        super().__init__(*args, **kwargs)
        self.lazy_commands = commands

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.lazy_commands)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in self.lazy_commands:
            return None
        module, attr = self.lazy_commands[name][0].split(":")
        return getattr(importlib.import_module(module), attr)

    def unknown(self, ctx: click.Context, name: str, what: str = "command") -> click.UsageError:
        """The error for a command name that is none of the group's, with the nearest."""
        close = difflib.get_close_matches(name, list(self.lazy_commands), n=1, cutoff=0.6)
        hint = (
            f"did you mean '{close[0]}'?"
            if close
            else f"the commands: {', '.join(self.lazy_commands)}"
        )
        return click.UsageError(f"no {what} '{name}': {hint} (--help lists the commands)", ctx)

    def resolve_command(self, ctx: click.Context, args: list[str]):
        if args and args[0] not in self.lazy_commands and not args[0].startswith("-"):
            raise self.unknown(ctx, args[0])
        return super().resolve_command(ctx, args)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        with formatter.section("Commands"):
            formatter.write_dl([(n, h) for n, (_, h) in self.lazy_commands.items()])
