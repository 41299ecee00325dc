"""What the results-table tests share: running a tools/ script, the part of a document between
a script's markers, and the check that README's part is what the script prints."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def run_tool(script, *args):
    """Runs ``tools/<script>`` with ``args``; returns the completed process (text output)."""
    return subprocess.run([sys.executable, str(ROOT / "tools" / script), *args], capture_output=True, text=True)


def section(document, begin, end):
    """The text between the one ``begin`` and the one ``end`` marker of ``ROOT/document``."""
    text = (ROOT / document).read_text()
    assert text.count(begin) == 1 and text.count(end) == 1, f"{document}: markers {begin!r}"
    return text.split(begin, 1)[1].split(end, 1)[0]


def readme_is_printed(script, *args, marker=""):
    """Runs ``tools/<script> args`` and asserts that it succeeds and that README's part between
    ``<!-- <script>[ marker]: begin -->`` and its end marker is exactly what it printed; returns
    the completed process."""
    out = run_tool(script, *args)
    assert out.returncode == 0, out.stderr
    name = f"{script} {marker}" if marker else script
    begin, end = f"<!-- {name}: begin -->", f"<!-- {name}: end -->"
    assert section("README.md", begin, end).strip() == out.stdout.strip()
    return out
