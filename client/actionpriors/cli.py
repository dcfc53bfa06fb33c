"""`actionpriors`: run the experiments against a prior store (by default an embedded one)."""

from __future__ import annotations

import time
from contextlib import ExitStack
from pathlib import Path
from typing import Annotated

import typer

from actionpriors.client import PriorClient
from actionpriors.embedded import embedded_store
from actionpriors.experiments import EXPERIMENTS
from actionpriors.experiments.protocol import PRIOR_USE, Context
from actionpriors.learner import PRIOR_USES

app = typer.Typer(help="Action priors: learners and experiments.", no_args_is_help=True, add_completion=False)


@app.callback()
def main() -> None:
    """Action priors: learners that explore with priors from a shared store."""


@app.command()
def experiment(
    name: Annotated[str, typer.Argument(help="An experiment, or `list` to see them.")],
    store_url: Annotated[
        str | None, typer.Option(help="A running store; default: an embedded one on a temporary SQLite file.")
    ] = None,
    api_key: Annotated[
        str | None, typer.Option(envvar="PRIORSTORE_API_KEY", help="The store's API key.")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="Results directory (default: ./results/NAME).")] = None,
    seed: Annotated[int, typer.Option(help="Seeds the run's one generator.")] = 0,
    quick: Annotated[
        bool, typer.Option("--quick", help="A much smaller run (seconds), for smoke tests.")
    ] = False,
    prior_use: Annotated[
        str, typer.Option(help=f"How learners use the prior: {', '.join(PRIOR_USES)}.")
    ] = PRIOR_USE,
) -> None:
    """Run one experiment: results as CSV, JSON and PNG, and a table on stdout."""
    if name == "list":
        for known in EXPERIMENTS.values():
            typer.echo(f"{known.name:<11} {known.summary}")
        return
    if prior_use not in PRIOR_USES:
        typer.echo(f"unknown prior use {prior_use!r}; known: {', '.join(PRIOR_USES)}", err=True)
        raise typer.Exit(2)
    chosen = EXPERIMENTS.get(name)
    if chosen is None:
        typer.echo(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}", err=True)
        raise typer.Exit(2)
    started = time.perf_counter()
    with ExitStack() as stack:
        url = store_url or stack.enter_context(embedded_store())
        client = stack.enter_context(PriorClient(base_url=url, api_key=api_key))
        context = Context(client, out or Path("results") / name, seed, quick, prior_use)
        report = chosen.run(context)
    typer.echo(report.table)
    typer.echo(f"\n{name} took {time.perf_counter() - started:.1f} s; wrote:")
    for path in report.files:
        typer.echo(f"  {path}")
