"""The README's "Add your own planner" examples run as written, so that they cannot rot.

Blocks are marked in the README with an HTML comment on the line before them:
`<!-- readme-test: file NAME -->` writes the block to NAME in a scratch directory,
`<!-- readme-test: commands -->` runs each `quadplan ...` command of the block there (as a fresh
process, with `--seeds` cut to one seed and `--out` kept inside the scratch directory, so the sweep
takes seconds), `<!-- readme-test: python -->` runs the block with this interpreter."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCK = re.compile(r"<!-- readme-test: (\w+)(?: ([^ ]+))? -->\n```\w*\n(.*?)```", re.S)


def blocks():
    return [(m[1], m[2], m[3]) for m in BLOCK.finditer(README.read_text())]


def commands(text: str) -> list[list[str]]:
    joined = text.replace("\\\n", " ")
    out = []
    for line in joined.splitlines():
        line = line.split("  #")[0].strip()
        if line.startswith("quadplan "):
            out.append(shlex.split(line))
    return out


def test_the_readme_marks_its_examples():
    kinds = [k for k, _, _ in blocks()]
    assert kinds.count("file") >= 1 and kinds.count("commands") >= 1 and kinds.count("python") >= 1


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    d = tmp_path_factory.mktemp("readme")
    for kind, name, text in blocks():
        if kind == "file":
            (d / name).write_text(text)
    return d


def _env():
    return dict(os.environ, MUJOCO_GL="disable")


def test_readme_commands_run(scratch):
    cmds = [c for kind, _, text in blocks() if kind == "commands" for c in commands(text)]
    assert len(cmds) >= 3
    for cmd in cmds:
        if "--seeds" in cmd:
            cmd[cmd.index("--seeds") + 1] = "0"
        proc = subprocess.run([sys.executable, "-m", "quadplan", *cmd[1:]], cwd=scratch, env=_env(),
                              capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, f"{shlex.join(cmd)}\n{proc.stderr[-2000:]}"
        if cmd[1] == "bench":
            out = scratch / cmd[cmd.index("--out") + 1]
            summary = (out / "summary.md").read_text()
            baseline = cmd[cmd.index("--baseline") + 1]
            assert f"## Paired comparison with {baseline}" in summary
            assert "fcdapf[rules=mamdani]" in summary


def test_readme_python_blocks_run(scratch):
    for kind, _, text in blocks():
        if kind == "python":
            proc = subprocess.run([sys.executable, "-c", text], cwd=scratch, env=_env(), capture_output=True,
                                  text=True, timeout=600)
            assert proc.returncode == 0, proc.stderr[-2000:]
            assert proc.stdout.strip(), "the example prints its result"
