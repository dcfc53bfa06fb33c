"""The README's Python example runs as written against a real store."""

import re
import runpy
from pathlib import Path

from .servers import running_server

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_python_example_runs(tmp_path, capsys):
    example = re.search(r"```python\n(.*?)```", README.read_text(), re.S)
    assert example is not None
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        script = tmp_path / "example.py"
        script.write_text(example.group(1).replace("http://127.0.0.1:8000", base_url))
        runpy.run_path(str(script), run_name="__main__")
    assert "mean return over the first 30 episodes:" in capsys.readouterr().out


def test_the_readme_own_environment_example_runs(tmp_path, capsys):
    section = README.read_text().split("## Your own environment", 1)[1]
    example = re.search(r"```python\n(.*?)```", section, re.S)
    assert example is not None
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        script = tmp_path / "own_env.py"
        script.write_text(example.group(1).replace("http://127.0.0.1:8000", base_url))
        runpy.run_path(str(script), run_name="__main__")
    out = capsys.readouterr().out
    goal, coverage = map(float, re.search(r"goal in (\d+)% .* coverage (\d+)%", out).groups())
    assert goal > 50 and coverage > 90, out
