"""The install steps the deployment rehearsal runs (``make test-deploy``) are the ones
docs/daemon.md#secure-deployment shows, line for line and in its order: what the docs tell an
engineer to type is what was seen to work. Runs anywhere (no VM)."""

from __future__ import annotations

import re
from pathlib import Path

from tests.deploy.test_deploy import INSTALL_STEPS, START_STEP

DOCS = Path(__file__).resolve().parents[2] / "docs/daemon.md"


def secure_deployment_block() -> list[str]:
    """The command lines of the first ``sh`` block of the Secure deployment section, each
    without its comment and its line continuation (the optional arguments after it)."""
    text = DOCS.read_text()
    section = text[text.index("\n## Secure deployment\n"):]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block, "no ```sh block in docs/daemon.md's Secure deployment"
    lines = []
    for line in block.group(1).splitlines():
        command = line.split(" #", 1)[0].rstrip().removesuffix("\\").rstrip()
        if command and not command.startswith(("#", " ")):
            lines.append(command)
    return lines


def test_the_rehearsed_install_steps_are_the_docs_lines_in_their_order():
    docs = secure_deployment_block()
    missing = [s for s in (*INSTALL_STEPS, START_STEP) if s not in docs]
    assert not missing, f"rehearsed but not in docs/daemon.md's Secure deployment: {missing}"
    where = [docs.index(s) for s in (*INSTALL_STEPS, START_STEP)]
    assert where == sorted(where), f"the docs' order differs: {where} in {docs}"


def test_the_docs_make_the_environment_from_the_system_python_and_put_it_on_path():
    docs = secure_deployment_block()
    first = docs.index(INSTALL_STEPS[0])
    assert "cd /opt/snakectl && make install PY=/usr/bin/python3" in docs[:first]
    assert "export PATH=/opt/snakectl/.venv/bin:$PATH" in docs[:first], (
        "the steps call snakectl: its environment's bin must be on PATH before them")
