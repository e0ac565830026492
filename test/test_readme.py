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


def test_readme_diagnosis_commands_run_as_written(tmp_path):
    """The diagnosis block of the README, command by command, in a scratch directory."""
    import shlex
    import subprocess
    import sys

    block = README.split("## Diagnosis: what is the model missing?", 1)[1].split("```bash\n", 1)[1].split("```")[0]
    commands = [line for line in block.splitlines() if line.startswith("tissue-sim ")]
    assert [c.split()[1] for c in commands] == ["synth", "diagnose", "fit"]
    for cmd in commands:
        args = shlex.split(cmd)[1:]
        r = subprocess.run([sys.executable, "-m", "tissue_sim_ros.cli", *args, *(["--starts", "2"] if args[0] in
                            ("diagnose", "fit") else [])], cwd=tmp_path, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f"{cmd}\n{r.stdout}\n{r.stderr}"
    import json

    doc = json.loads((tmp_path / "d.json").read_text())
    assert doc["recommended"] == "lateral_tension" and (tmp_path / "report" / "index.html").is_file()
    assert json.loads((tmp_path / "fit.json").read_text())["rmse_N"] < 1.3 * 0.004
