"""The one way hindex's command lines are made: verbs whose arguments are dataclasses.

Each verb (``train``, ``adapter push``...) names a dataclass with a docstring per field;
``tyro`` turns it into the verb's flags, so a flag cannot be dropped between the command line
and the config it fills. Both ``hindex-repr`` and ``hindex-rl`` are an ``App`` of verbs and
share one error policy: a ``HindexError`` (a bad input, a missing file, a refused run folder)
prints one line, ``error: ...``, and exits 2; anything else is a bug and prints its traceback.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ConfigError, HindexError

EXPLICIT = "explicit"
"""A verb's arguments dataclass with a (suppressed) field of this name receives the dotted paths of
the fields whose flags were typed (``typed_fields``): what the user chose, as opposed to defaults."""


@dataclass
class RunFolderArgs:
    """The flags of every command that writes a run folder."""

    out: Path
    """Run folder (config.json, metrics.csv, checkpoint, plots, DONE.json)."""
    resume: bool = False
    """Continue the run in OUT from its checkpoint (the stored settings must match, except the
    few the command documents as safe to change, such as more iterations)."""
    overwrite: bool = False
    """Delete the run in OUT and start again."""
    dry_run: bool = False
    """Print the resolved config the run would record (JSON) and stop; nothing is written."""

    @property
    def mode(self) -> str:
        """The ``RunDir.start`` mode these flags ask for."""
        if self.resume and self.overwrite:
            raise ConfigError("give --resume or --overwrite, not both")
        return "resume" if self.resume else "overwrite" if self.overwrite else "new"


@dataclass(frozen=True)
class Verb:
    """One command: ``name`` (one or two words), its arguments dataclass and what it runs."""

    name: str
    args: type
    run: Callable[[Any], int | None]
    help: str
    aliases: tuple[str, ...] = ()
    """Older spellings that still work (e.g. ``adapter-push`` for ``adapter push``)."""

    @property
    def words(self) -> tuple[str, ...]:
        return tuple(self.name.split())


class App:
    """A command line of verbs; ``main(argv)`` parses, runs and applies the error policy."""

    def __init__(self, prog: str, description: str, verbs: Sequence[Verb]) -> None:
        self.prog, self.description, self.verbs = prog, description, list(verbs)

    def find(self, argv: Sequence[str]) -> tuple[Verb, list[str]]:
        """The verb ``argv`` starts with (longest match, aliases included) and the rest of it."""
        argv = list(argv)
        best: tuple[int, Verb] | None = None
        for verb in self.verbs:
            for spelling in (verb.name, *verb.aliases):
                words = spelling.split()
                if argv[: len(words)] == words and (best is None or len(words) > best[0]):
                    best = (len(words), verb)
        if best is None:
            raise SystemExit(self._usage(argv[0] if argv else None))
        n, verb = best
        return verb, argv[n:]

    def parse(self, argv: Sequence[str]) -> tuple[Verb, Any]:
        """(verb, its parsed arguments) for ``argv``, without running anything."""
        import tyro

        verb, rest = self.find(argv)
        args = tyro.cli(verb.args, args=rest, prog=f"{self.prog} {verb.name}", description=verb.help)
        if any(f.name == EXPLICIT for f in dataclasses.fields(verb.args)):
            args = dataclasses.replace(args, **{EXPLICIT: tuple(sorted(typed_fields(verb.args, rest)))})
        return verb, args

    def main(self, argv: Sequence[str] | None = None) -> int:
        """Entry point: parse, run, and turn a ``HindexError`` into one line and exit status 2."""
        argv = list(sys.argv[1:] if argv is None else argv)
        if not argv or argv[0] in ("-h", "--help"):
            print(self._usage(None, full=True))
            return 0 if argv else 2
        verb, args = self.parse(argv)
        try:
            return int(verb.run(args) or 0)
        except HindexError as exc:
            print(f"error: {one_line(exc)}", file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("interrupted", file=sys.stderr)
            return 130

    def _usage(self, bad: str | None, *, full: bool = False) -> str:
        width = max(len(v.name) for v in self.verbs)
        lines = [f"usage: {self.prog} VERB [--help] [OPTIONS]", "", self.description, "", "verbs:"]
        lines += [f"  {v.name:<{width}}  {v.help}" for v in self.verbs]
        if bad is not None and not full:
            names = ", ".join(v.name for v in self.verbs)
            return f"{self.prog}: unknown verb {bad!r}; verbs: {names}. Run `{self.prog} --help`."
        return "\n".join(lines)


def typed_fields(args_cls: type, argv: Sequence[str]) -> frozenset[str]:
    """The fields of ``args_cls`` (dotted paths through nested dataclasses, e.g.
    ``config.train.eval_episodes``) whose flags appear in ``argv``, in any spelling tyro accepts
    (aliases, ``--no-`` forms, ``--flag=value``). A flag typed with the default value counts:
    this is what the user said, not which values differ from the defaults."""
    import warnings

    import tyro.extras

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # the parser is read, never run
        parser = tyro.extras.get_parser(args_cls)
    by_flag = {s: a.dest.replace("-", "_") for a in parser._actions for s in a.option_strings if a.dest != "help"}
    given = set()
    for token in argv:
        if token == "--":
            break
        flag = token.split("=", 1)[0]
        if flag in by_flag:
            given.add(by_flag[flag])
    return frozenset(given)


def one_line(exc: BaseException) -> str:
    """An exception's message folded onto one line (lists joined with '; ')."""
    parts = [p.strip(" -*") for p in str(exc).splitlines()]
    return "; ".join(p for p in parts if p)
