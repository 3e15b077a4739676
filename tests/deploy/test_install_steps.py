"""The install steps the deployment rehearsal runs (``make test-deploy``) are the ones
docs/daemon.md#secure-deployment and the README's real-robot quick start show, line for line
and in their order: what the docs tell an engineer to type is what was seen to work. Runs
anywhere (no VM)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.deploy.test_deploy import INSTALL_STEPS, START_STEP

REPO = Path(__file__).resolve().parents[2]
#: where the install steps are written: the file and the heading of the section whose first
#: ``sh`` block they are
PLACES = [("docs/daemon.md", "## Secure deployment"), ("README.md", "## Quick start 2")]


def install_block(doc: str, heading: str) -> list[str]:
    """The command lines of the first ``sh`` block of the section, each without its comment
    and its line continuation (the optional arguments after it)."""
    text = (REPO / doc).read_text()
    section = text[text.index(f"\n{heading}"):]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, f"no ```sh block in {doc}'s {heading}"
    lines = []
    for line in block.group(1).splitlines():
        command = line.split(" #", 1)[0].rstrip().removesuffix("\\").rstrip()
        if command and not command.startswith(("#", " ")):
            lines.append(command)
    return lines


@pytest.mark.parametrize(("doc", "heading"), PLACES)
def test_the_rehearsed_install_steps_are_the_docs_lines_in_their_order(doc, heading):
    docs = install_block(doc, heading)
    missing = [s for s in (*INSTALL_STEPS, START_STEP) if s not in docs]
    assert not missing, f"rehearsed but not in {doc}'s {heading}: {missing}"
    where = [docs.index(s) for s in (*INSTALL_STEPS, START_STEP)]
    assert where == sorted(where), f"the docs' order differs: {where} in {docs}"


@pytest.mark.parametrize(("doc", "heading"), PLACES)
def test_the_docs_make_the_environment_from_the_system_python_and_put_it_on_path(doc, heading):
    docs = install_block(doc, heading)
    first = docs.index(INSTALL_STEPS[0])
    assert "cd /opt/snakectl && make install PY=/usr/bin/python3" in docs[:first]
    assert "export PATH=/opt/snakectl/.venv/bin:$PATH" in docs[:first], (
        "the steps call snakectl: its environment's bin must be on PATH before them")
