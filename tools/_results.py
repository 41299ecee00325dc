"""What the README table printers share: a results file's checks and the command line that
reads one (standard library only)."""

import argparse
import json
import sys
from pathlib import Path


class Invalid(Exception):
    """A results file that lacks a field or contradicts itself."""


def need(d, where, *keys):
    """Raises `Invalid` naming the fields of `keys` missing from `d` (at `where`)."""
    missing = [k for k in keys if k not in d]
    if missing:
        raise Invalid(f"{where}: missing field(s) {', '.join(missing)}")


def main(doc, default, check, render, parts=None):
    """Reads the JSON named on the command line (or `default`), checks it with `check` and
    prints `render(d, file name[, part])`; a bad file (also one `render` finds `Invalid`) is one
    line on stderr and exit 1."""
    ap = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    ap.add_argument("json", nargs="?", default=str(default))
    if parts:
        ap.add_argument("--part", choices=parts, default=parts[0])
    a = ap.parse_args()
    path = Path(a.json)
    tool = Path(sys.argv[0]).name
    try:
        d = json.loads(path.read_text())
        check(d)
        text = render(d, path.name, a.part) if parts else render(d, path.name)
    except (OSError, json.JSONDecodeError, Invalid) as e:
        print(f"{tool}: {path}: {e}", file=sys.stderr)
        sys.exit(1)
    print(text)
