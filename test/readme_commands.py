"""The shell commands of the README (and docs/setup.md) and how test/test_readme_commands.py runs them.

:func:`sh_commands` reads every line of a Markdown file's ```sh blocks: a command, its trailing comment
stripped, and whether it ends in ``&`` (started in the background). :class:`Run` says how the test runs one:
the README text with the substitutions it lists (a shorter duration, a coarser resolution, the test's own
domain id), nothing else.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

FENCE = re.compile(r"^```(\w*)\s*$")


@dataclass(frozen=True)
class Command:
    """One command line of a ```sh block."""

    text: str  # as written, without its comment and without a trailing "&"
    background: bool  # ends in "&"
    source: str  # file:line


def strip_comment(line: str) -> str:
    """``line`` without its shell comment: from a ``#`` that starts a word, outside quotes (``L#4`` is none)."""
    out, quote = [], ""
    for i, ch in enumerate(line):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            break
        out.append(ch)
    return "".join(out).strip()


def sh_commands(path: Path) -> list[Command]:
    """Every command line of the ```sh blocks of the Markdown file ``path``, in order."""
    commands: list[Command] = []
    in_sh = False
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    for number, line in enumerate(lines, 1):
        fence = FENCE.match(line.strip())
        if fence:
            in_sh = not in_sh and fence.group(1) in ("sh", "bash", "shell", "console")
            continue
        if not in_sh:
            continue
        text = strip_comment(line)
        if not text:
            continue
        background = text.endswith("&") and not text.endswith("&&")
        if background:
            text = text[:-1].rstrip()
        commands.append(Command(text, background, f"{Path(path).name}:{number}"))
    return commands


@dataclass(frozen=True)
class Run:
    """How the test runs one README command: by which test, with which substitutions of its text.

    ``replace``: (as written, as run) pairs applied to the text; ``append``: arguments added at the end;
    ``env``: variables set for it; ``why``: what the substitution shortens. Without any, the command runs
    exactly as written.
    """

    test: str
    replace: tuple[tuple[str, str], ...] = ()
    append: str = ""
    env: dict[str, str] = field(default_factory=dict)
    why: str = ""

    def command(self, text: str, **values: str) -> str:
        """``text`` as the test runs it; ``{name}`` in a substitution is ``values[name]``."""
        for old, new in self.replace:
            if old not in text:
                raise AssertionError(f"{text!r}: the substitution {old!r} -> {new!r} no longer applies")
            text = text.replace(old, new.format(**values))
        if self.append:
            text = f"{text} {self.append.format(**values)}"
        return text
