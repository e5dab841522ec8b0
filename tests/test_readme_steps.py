"""The README's command lines read only files that an earlier line writes or that the repository ships."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
READS, WRITES = ("--model", "--init-model", "--instances", "--resume"), ("--save", "--out")


def _command_lines() -> list[list[str]]:
    """Each ``sb3-r2 ...`` line of the README's bash blocks, continuation lines joined, comments dropped."""
    blocks = re.findall(r"```bash\n(.*?)```", (ROOT / "README.md").read_text(), re.S)
    lines = []
    for block in blocks:
        for line in block.replace("\\\n", " ").splitlines():
            words = shlex.split(line, comments=True)
            if words[:1] == ["sb3-r2"]:
                lines.append(words)
    return lines


def test_every_file_a_readme_command_reads_is_written_before_or_shipped():
    lines = _command_lines()
    assert len(lines) >= 8
    written: set[str] = set()
    for words in lines:
        for flag, value in zip(words, words[1:]):
            if flag in READS:
                assert value in written or (ROOT / value).is_file(), f"{' '.join(words)}: {value} is read before it exists"
        written |= {value.rstrip("/") for flag, value in zip(words, words[1:]) if flag in WRITES}
