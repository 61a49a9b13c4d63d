"""The command-line reference of docs/reference/cli.md, written from the parser itself between
``<!-- cli-reference -->`` and ``<!-- /cli-reference -->``, so the page (on the site and on
GitHub alike) holds it as text and cannot drift from the code: ``--check`` (CI, and
tests/cosim/test_docs.py) fails if the page is not what the parser says.

    python scripts/cli_reference.py [--check]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
PAGE = ROOT / "docs" / "reference" / "cli.md"
MARK, END = "<!-- cli-reference -->", "<!-- /cli-reference -->"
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


def page_with_reference(text: str) -> str:
    """The page's text with the reference between the marks (after the first mark if there is
    no end mark yet)."""
    head, _, rest = text.partition(MARK)
    _, _, tail = rest.partition(END) if END in rest else ("", "", "")
    return f"{head}{MARK}\n{reference()}\n{END}\n{tail.lstrip(chr(10))}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if the page is not up to date")
    args = ap.parse_args(argv)
    text = PAGE.read_text()
    new = page_with_reference(text)
    if args.check:
        if new != text:
            print(f"{PAGE}: the command-line reference is out of date: python scripts/cli_reference.py",
                  file=sys.stderr)
            return 1
        return 0
    PAGE.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
