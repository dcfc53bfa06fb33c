"""The README's Python examples and curl block run as written against a real store; the
examples a newcomer reruns run twice."""

import re
import runpy
import subprocess

import httpx

from ..support import ROOT, running_server

README = ROOT / "README.md"


def run_example(tmp_path, heading: str, times: int) -> None:
    """Run the first Python block after ``heading`` (``""``: the README's first) ``times``
    times on one store, as a user pastes it."""
    section = README.read_text().split(heading, 1)[1] if heading else README.read_text()
    example = re.search(r"```python\n(.*?)```", section, re.S)
    assert example is not None
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        script = tmp_path / "example.py"
        script.write_text(example.group(1).replace("http://127.0.0.1:8000", base_url))
        for _ in range(times):
            runpy.run_path(str(script), run_name="__main__")


def test_the_readme_python_example_runs_twice(tmp_path, capsys):
    """As a newcomer does: run it, then run it again on the same store (no 409 the second time)."""
    run_example(tmp_path, "", times=2)
    assert capsys.readouterr().out.count("mean return over the first 30 episodes:") == 2


def test_the_readme_curl_block_reruns_without_counting_twice(tmp_path):
    """Every write in the block carries an Idempotency-Key: a second run replays them all."""
    section = README.read_text().split("## Use the API from curl", 1)[1]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block is not None
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        script = block.group(1).replace("localhost:8000", base_url.removeprefix("http://"))
        runs = [
            subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60) for _ in "ab"
        ]
        state = httpx.get(f"{base_url}/v1/domains/maze").json()
        ledger = httpx.get(f"{base_url}/v1/domains/maze/contributions").json()["contributions"]
    for run in runs:
        assert run.returncode == 0, run.stderr
        assert '"error"' not in run.stdout, run.stdout
        assert "304" in run.stdout
    # two submissions and one retraction, once each: the rerun counted nothing
    assert (state["version"], state["n_contributions"]) == (3, 1)
    assert [c["retracted_at"] is not None for c in ledger] == [True, False]


def test_the_readme_own_environment_example_runs(tmp_path, capsys):
    run_example(tmp_path, "## Your own environment", times=2)  # the domain is reused, not a 409
    out = capsys.readouterr().out
    results = re.findall(r"goal in (\d+)% .* coverage (\d+)%", out)
    assert len(results) == 2, out
    assert results[0] == results[1], out  # a rerun submits nothing again: the same answer
    shown = re.search(r"It prints `(goal in .*?)`", README.read_text().split("## Your own environment", 1)[1])
    assert shown is not None and shown.group(1) in out, out


def test_the_reproducible_priors_example_runs(tmp_path, capsys):
    run_example(tmp_path, "### Reproducible priors", times=1)
    printed = capsys.readouterr().out
    assert "left out [1] - probs at a: [0.16666667 0.33333333 0.33333333 0.16666667]" in printed, printed
