"""The README's "Reproducible priors" example runs as written and prints what it says."""

import re
import runpy

from ..support import running_server
from .test_readme import README


def test_the_reproducible_priors_example_runs(tmp_path, capsys):
    section = README.read_text().split("### Reproducible priors", 1)[1]
    example = re.search(r"```python\n(.*?)```", section, re.S)
    assert example is not None
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        script = tmp_path / "example.py"
        script.write_text(example.group(1).replace("http://127.0.0.1:8000", base_url))
        runpy.run_path(str(script), run_name="__main__")
    printed = capsys.readouterr().out
    assert "left out [1] - probs at a: [0.16666667 0.33333333 0.33333333 0.16666667]" in printed, printed
