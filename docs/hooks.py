"""mkdocs hook: the command-line reference, written from the parser itself at every build
(``<!-- cli-reference -->`` in a page is replaced by it), so it cannot drift from the code."""

from __future__ import annotations

import argparse

MARK = "<!-- cli-reference -->"
COMMON = {"verbose", "log_level", "log_file", "json"}  # every command's, listed once


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _arguments(p: argparse.ArgumentParser) -> list[str]:
    rows = ["| argument | what |", "|---|---|"]
    for a in p._actions:
        if isinstance(a, (argparse._HelpAction, argparse._SubParsersAction)) or a.help == argparse.SUPPRESS:
            continue
        if a.dest in COMMON:
            continue
        name = ", ".join(f"`{s}`" for s in a.option_strings) or f"`{a.metavar or a.dest}`"
        if a.option_strings and a.nargs != 0:
            name += f" `{a.metavar or a.dest.upper()}`"
        what = a.help or ""
        if a.choices and not isinstance(a, argparse._StoreConstAction):
            what += f" (one of: {', '.join(map(str, a.choices))})"
        if a.option_strings and a.default not in (None, False, argparse.SUPPRESS) and "default" not in what:
            what += f" (default: {a.default})"
        rows.append(f"| {name} | {_cell(what)} |")
    return rows


def reference() -> str:
    from orchestrator.cli import build_parser

    ap = build_parser(["serve"])  # with every transport's serving options
    sub = next(a for a in ap._actions if isinstance(a, argparse._SubParsersAction))
    helps = {c.dest: c.help for c in sub._choices_actions}
    out = ["## Every command", "", "Options of every command: `-v`, `--log-level`, `--log-file` (before or after it), "
           "`--json` (what the command reports, as one JSON object; a server prints one per event), `-h`.", ""]
    for name, p in sub.choices.items():
        out += [f"### formation {name}", "", _cell(helps.get(name, "")), "", "```", p.format_usage().strip(), "```", ""]
        out += _arguments(p) + [""]
    return "\n".join(out)


def on_page_markdown(markdown, page, config, files, **kw):
    return markdown.replace(MARK, reference()) if MARK in markdown else markdown
