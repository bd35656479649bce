"""The help screens show examples, and every option an example uses exists."""
from __future__ import annotations

import re
import shlex

import pytest
from click.testing import CliRunner

from msxfer.cli import main

EXAMPLED = ("transfer", "skeleton", "train", "evaluate")


def _example_lines(text: str) -> list[list[str]]:
    """The command lines of a help screen's Examples block, each split into words, comments cut."""
    block = text.split("Examples:", 1)[1]
    lines = [line.split("#", 1)[0].strip() for line in block.splitlines()]
    return [shlex.split(line.split(">", 1)[0]) for line in lines if "msxfer" in line]


def _help(*args: str) -> str:
    result = CliRunner().invoke(main, [*args, "--help"])
    assert result.exit_code == 0, result.output
    return result.output


def test_top_level_help_says_where_to_start():
    text = _help()
    assert "Start with `transfer`" in text
    starts = [words for words in _example_lines(text) if words[:2] == ["msxfer", "transfer"]]
    assert starts, "the top-level help shows no transfer example"


@pytest.mark.parametrize("command", EXAMPLED)
def test_examples_use_only_real_options(command):
    lines = _example_lines(_help(command))
    assert any(words[1:2] == [command] for words in lines if words[0] == "msxfer"), \
        f"`msxfer {command} --help` shows no example of itself"
    for words in lines:
        i = words.index("msxfer")
        name = words[i + 1]
        if name not in main.commands:
            continue
        known = {opt for p in main.commands[name].params for opt in (*p.opts, *p.secondary_opts)}
        used = {w.split("=", 1)[0] for w in words[i + 2:] if re.match(r"--?[a-zA-Z]", w)}
        assert used <= known | {"--help", "-h"}, f"{' '.join(words)}: unknown {sorted(used - known)}"
