"""Every command of the CLI is documented in the README (as ``msxfer <command>``)."""
from __future__ import annotations

import re
from pathlib import Path

from msxfer.cli import main

README = Path(__file__).resolve().parents[1] / "README.md"


def test_every_command_is_documented_in_the_readme():
    assert README.is_file(), f"{README} is missing"
    text = README.read_text(encoding="utf-8")
    assert main.commands, "the click group has no commands"
    missing = [c for c in sorted(main.commands) if not re.search(rf"\bmsxfer {re.escape(c)}\b", text)]
    assert not missing, f"README.md does not document: {', '.join('msxfer ' + c for c in missing)}"
