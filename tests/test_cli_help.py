"""The command line's help shows what its help texts say: rich markup (on in typer's help)
would read a parameter-file table such as ``[tires]`` as a style tag and drop it."""

from __future__ import annotations

import re

import pytest
import typer
from typer.testing import CliRunner

from headingctl.cli import app

runner = CliRunner()
GROUP = typer.main.get_command(app)
#: A bracketed word of a help text, as the user should read it (e.g. [tires], .[web]).
BRACKETED = re.compile(r"\[([A-Za-z_][A-Za-z0-9_.]*)\]")


def _texts(cmd) -> list[str]:
    """The command's help and its options' (typer's own click: duck-typed)."""
    return [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]


@pytest.mark.parametrize("name", sorted(GROUP.commands))
def test_bracketed_words_survive_the_help(name: str) -> None:
    words = {w for t in _texts(GROUP.commands[name]) for w in BRACKETED.findall(t)}
    if name in ("design", "follow", "serve"):  # the test sees the words it checks
        assert words
    res = runner.invoke(app, [name, "--help"], env={"COLUMNS": "400"}, terminal_width=400)
    assert res.exit_code == 0, res.output
    shown = re.sub(r"\s+", " ", res.output)
    missing = sorted(w for w in words if f"[{w}]" not in shown)
    assert not missing, f"headingctl {name} --help drops {missing}"
