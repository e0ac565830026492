"""Every Python example in the README runs, and the numbers it quotes are the numbers it prints."""

import contextlib
import io
import re
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")


def test_readme_python_examples_run():
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "README has no python example"
    for code in blocks:
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), {})
        for quoted in re.findall(r"print\(.*\)\s*#\s*(.+)", code):
            assert quoted.strip() in out.getvalue(), f"README says {quoted!r}, example printed {out.getvalue()!r}"


def test_readme_names_the_two_commands_once_in_quick_start():
    quick = README.split("## Quick start", 1)[1].split("##", 1)[0]
    cmds = re.findall(r"^bash scripts/\S+", quick, flags=re.M)
    assert cmds == ["bash scripts/demo.sh", "bash scripts/test.sh"]
