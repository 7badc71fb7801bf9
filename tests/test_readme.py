"""Every ``$ needlebend ...`` line of the README runs as written (issue 12, first run).

The lines (and the ``$ python docs/...`` lines that make their inputs) are taken from the README's code blocks (a trailing ``\\`` continues a
line; ``  # ...`` ends it with a comment) and run in order, as new processes,
in a fresh folder that holds the README's input files and scripts (``docs/data``, ``docs/examples``). A command
shown with one line of output must print that line (a JSON line: the same
values; ``error: ...``: exit code 2 and that line on stderr); every other
command must exit 0.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
_BOX = re.compile(r"[│┃┏┌└┗━─]")


def readme_commands(text: str) -> list[tuple[str, list[str]]]:
    """(command line without ``$ ``, the output lines shown under it) for every ``$ needlebend`` line."""
    out: list[tuple[str, list[str]]] = []
    for block in re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S):
        lines = block.splitlines()
        i = 0
        while i < len(lines):
            line = lines[i]
            if not line.startswith(("$ needlebend", "$ python docs/")):
                i += 1
                continue
            cmd = line[2:]
            while cmd.rstrip().endswith("\\") and i + 1 < len(lines):
                i += 1
                cmd = cmd.rstrip()[:-1] + " " + lines[i].strip()
            cmd = re.split(r"\s{2,}#", cmd)[0].strip()
            shown = []
            while i + 1 < len(lines) and not lines[i + 1].startswith("$ "):
                i += 1
                shown.append(lines[i])
            out.append((cmd, shown))
            i += 1
    return out


def test_the_readme_has_commands_to_run():
    cmds = [c for c, _ in readme_commands(README.read_text(encoding="utf-8")) if c.startswith("needlebend")]
    assert len(cmds) >= 12
    assert any(c.startswith("needlebend track-us") for c in cmds) and any(c.startswith("needlebend sample") for c in cmds)
    assert "needlebend: command not found" not in README.read_text(encoding="utf-8")
    assert "source .venv/bin/activate" in README.read_text(encoding="utf-8")


def test_every_readme_command_runs_as_written(tmp_path):
    for sub in ("data", "examples"):
        shutil.copytree(ROOT / "docs" / sub, tmp_path / "docs" / sub)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    failures = []
    for cmd, shown in readme_commands(README.read_text(encoding="utf-8")):
        words = shlex.split(cmd)
        argv = [sys.executable, *words[1:]] if words[0] == "python" else [sys.executable, "-m", "needlebend.cli", *words[1:]]
        proc = subprocess.run(argv, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
        one = shown[0] if len(shown) == 1 and not _BOX.search(shown[0]) else None
        if one is not None and one.startswith("error:"):
            if proc.returncode != 2 or proc.stderr.strip() != one:
                failures.append(f"{cmd}\n  expected exit 2 and {one!r}\n  got {proc.returncode}: {proc.stderr.strip()!r}")
            continue
        if proc.returncode != 0:
            failures.append(f"{cmd}\n  exit {proc.returncode}: {proc.stderr.strip()[-500:]}")
            continue
        if one is not None and one.startswith("{"):
            if json.loads(proc.stdout) != json.loads(one):
                failures.append(f"{cmd}\n  printed {proc.stdout.strip()[:300]}\n  README shows {one[:300]}")
        elif one is not None and proc.stdout.strip() != one.strip():
            failures.append(f"{cmd}\n  printed {proc.stdout.strip()!r}\n  README shows {one.strip()!r}")
    assert not failures, "\n".join(failures)


@pytest.mark.parametrize("argv", [[], ["--help"]])
def test_needlebend_alone_prints_the_usage_and_exits_0(argv):
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"), MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, "-m", "needlebend.cli", *argv], env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("Usage: needlebend") and "Commands:" in proc.stdout and "predict" in proc.stdout
    assert proc.stderr == ""
