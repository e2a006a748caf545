"""Every command the README and the docs show runs as written: its subcommands and flags
exist (the CLI's own parser accepts them), ``make`` targets exist, and a bare
``imageglove`` comes after the line that puts it on PATH."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from imageglove.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
ACTIVATE = ". .venv/bin/activate"
SHELLS = ("sh", "bash", "console")
PROGRAMS = ("imageglove ", ".venv/bin/imageglove ")
INLINE = re.compile(r"`((?:\.venv/bin/)?imageglove [a-z][^`]*)`")


def _blocks(text: str) -> list[tuple[str, list[str]]]:
    """Each fenced block: (its language, its lines)."""
    blocks: list[tuple[str, list[str]]] = []
    inside = False
    for line in text.splitlines():
        if line.startswith("```"):
            inside = not inside
            if inside:
                blocks.append((line[3:].strip(), []))
        elif inside:
            blocks[-1][1].append(line)
    return blocks


def _words(line: str) -> list[str]:
    return shlex.split(line, comments=True)


def _args(words: list[str]) -> list[str]:
    """The words after the program; ``[--flag value]`` taken as given, a synopsis's
    alternatives (``a | b``) and repeats (``FILE...``) as one of them."""
    out = []
    for w in words[1:]:
        w = w.strip("[]").removesuffix("...")
        if w and w != "|":
            out.append(w)
    return out


def _parse_error(args: list[str]) -> str | None:
    """The parser's complaint about ``imageglove args``, or None."""
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(args)
    except SystemExit as exc:
        if exc.code not in (0, None):
            return err.getvalue().strip() or f"exit {exc.code}"
    return None


def _shown() -> tuple[list[tuple[str, str]], list[tuple[str, str]]]:
    """(commands to run as written: shell blocks; synopses: other blocks' and the text's
    ``imageglove ...`` spans), each as (file, line)."""
    commands, synopses = [], []
    for doc in DOCS:
        text = doc.read_text()
        for lang, lines in _blocks(text):
            for line in lines:
                if not line.startswith(PROGRAMS):
                    continue
                (commands if lang in SHELLS else synopses).append((doc.name, line))
        synopses += [(doc.name, span) for span in INLINE.findall(re.sub(r"\s+", " ", text))]
    return commands, synopses


COMMANDS, SYNOPSES = _shown()


def test_the_readme_shows_its_commands() -> None:
    assert sum(doc == "README.md" for doc, _ in COMMANDS) >= 15


@pytest.mark.parametrize(("doc", "line"), COMMANDS, ids=[f"{d}:{c[:70]}" for d, c in COMMANDS])
def test_every_command_shown_parses(doc: str, line: str) -> None:
    error = _parse_error(_args(_words(line)))
    assert error is None, f"{doc}: `{line}`: {error}"


@pytest.mark.parametrize(("doc", "line"), SYNOPSES, ids=[f"{d}:{c[:70]}" for d, c in SYNOPSES])
def test_every_command_named_exists(doc: str, line: str) -> None:
    # A synopsis or a sentence may leave out what the command requires (or a flag's value,
    # naming just the flag) and write a value
    # as a placeholder (--fps F) or as alternatives (--method thesis|full), nothing else.
    args = _args(_words(line))
    k = next((i for i, a in enumerate(args) if "|" in a), None)
    variants = [args] if k is None else [[*args[:k], v, *args[k + 1 :]] for v in args[k].split("|")]
    for variant in variants:
        error = _parse_error(variant)
        placeholder = error is not None and re.search(r"got '[A-Z][A-Z_]*'", error)
        left_out = error is not None and (
            "arguments are required" in error or "expected one argument" in error
        )
        ok = error is None or left_out or placeholder
        assert ok, f"{doc}: `{line}`: {error}"


def test_bare_commands_come_after_the_activate_line() -> None:
    for doc in DOCS:
        for lang, lines in _blocks(doc.read_text()):
            if lang not in SHELLS:
                continue
            active = False
            for line in lines:
                active = active or _words(line) == ACTIVATE.split()
                if line.startswith("imageglove "):
                    assert active, (
                        f"{doc.name}: `{line}` is not on PATH in a new shell: put "
                        f"'{ACTIVATE}' above it in its block, or write .venv/bin/imageglove"
                    )


def test_make_targets_shown_exist() -> None:
    targets = set(re.findall(r"^([A-Za-z][\w.-]*):", (ROOT / "Makefile").read_text(), re.M))
    for doc in DOCS:
        for lang, lines in _blocks(doc.read_text()):
            for line in lines:
                words = _words(line) if lang in SHELLS else []
                if words[:1] == ["make"]:
                    assert set(words[1:]) <= targets, f"{doc.name}: `{line}`"
