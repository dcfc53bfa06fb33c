"""The Python examples and curl block of the README and docs/ run as written against a real
store; the examples a newcomer reruns run twice."""

import re
import runpy
import subprocess
from collections.abc import Callable
from pathlib import Path

import httpx

from ..support import ROOT, running_server

README = ROOT / "README.md"
EXPERIMENTS = ROOT / "docs" / "experiments.md"


def block_after(heading: str, language: str, page: Path = README) -> str:
    """The first ``language`` block after ``heading`` in ``page`` (``""``: the page's first)."""
    text = page.read_text()
    section = text.split(heading, 1)[1] if heading else text
    block = re.search(rf"```{language}\n(.*?)```", section, re.S)
    assert block is not None, (page.name, heading, language)
    return block.group(1)


def run_example(
    tmp_path,
    heading: str,
    times: int,
    prepare: Callable[[str], None] | None = None,
    page: Path = README,
) -> None:
    """Run the first Python block after ``heading`` in ``page`` ``times`` times on one store, as
    a user pastes it (after ``prepare(base_url)``, which may fill the store first)."""
    example = block_after(heading, "python", page)
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        if prepare is not None:
            prepare(base_url)
        script = tmp_path / "example.py"
        script.write_text(example.replace("http://127.0.0.1:8000", base_url))
        for _ in range(times):
            runpy.run_path(str(script), run_name="__main__")


def test_the_readme_python_example_runs_twice(tmp_path, capsys):
    """As a newcomer does: run it, then run it again on the same store (no 409 the second time)."""
    run_example(tmp_path, "", times=2)
    printed = [line for line in capsys.readouterr().out.splitlines() if "mean return" in line]
    assert len(printed) == 2 and printed[0] == printed[1]  # the second run counted nothing again


def normalised(output: str) -> list[str]:
    """The lines of the curl block's output without what differs between stores and runs:
    times, the database's path, the schema revision and the package's version."""
    output = re.sub(r'"\d{4}-\d\d-\d\dT[\d:.]+Z"', '"<time>"', output)
    output = re.sub(r'"(database|schema_revision|schema_head|version)":"[^"]*"', r'"\1":"<\1>"', output)
    return output.splitlines()


def test_the_readme_curl_block_prints_what_it_shows_and_reruns_without_counting_twice(tmp_path):
    """Every write in the block carries an Idempotency-Key: a second run replays them all,
    with the first run's answers byte for byte."""
    block = block_after("## Use the API from curl", "sh")
    shown = block_after("## Use the API from curl", "text")
    with running_server(f"sqlite:///{tmp_path / 'store.sqlite'}") as base_url:
        host = base_url.removeprefix("http://")
        script = block.replace("localhost:8000", host)
        runs = [
            subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60) for _ in "ab"
        ]
        state = httpx.get(f"{base_url}/v1/domains/maze").json()
        ledger = httpx.get(f"{base_url}/v1/domains/maze/contributions").json()["contributions"]
    for run in runs:
        assert run.returncode == 0, run.stderr
        assert '"error"' not in run.stdout, run.stdout
    first, again = (run.stdout.replace(host, "localhost:8000").splitlines() for run in runs)
    assert normalised(runs[0].stdout.replace(host, "localhost:8000")) == normalised(shown)
    writes = [0, 1, 2, 7]  # the domain, the two submissions and the retraction
    assert [again[i] for i in writes] == [first[i] for i in writes]
    assert again[3] != first[3]  # a read shows the store as it is: the Q-function retracted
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


def other_domain_with_contributions(base_url: str) -> None:
    """A store that is not new: contribution ids no longer start at 1."""
    httpx.post(f"{base_url}/v1/domains", json={"name": "elsewhere", "actions": ["a", "b"]}).raise_for_status()
    for _ in range(2):
        q = {"observations": ["x"], "q": [[1, 0]]}
        httpx.post(f"{base_url}/v1/domains/elsewhere/q-functions", json=q).raise_for_status()


def test_the_reproducible_priors_example_prints_what_it_shows_twice_on_any_store(tmp_path, capsys):
    heading = "## Reproducible priors"
    run_example(tmp_path, heading, times=2, prepare=other_domain_with_contributions, page=EXPERIMENTS)
    printed = capsys.readouterr().out
    shown = block_after(heading, "text", EXPERIMENTS).strip()
    assert printed.splitlines() == [shown, shown], printed
