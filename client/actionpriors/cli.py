"""`actionpriors`: run the experiments against a prior store (by default an embedded one)."""

from __future__ import annotations

import json
import time
from contextlib import ExitStack
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, NoReturn, cast

import typer

from actionpriors.errors import AuthenticationError, NotFoundError, PriorStoreError
from actionpriors.extras import MissingExtraError, require_extra

if TYPE_CHECKING:
    from actionpriors.client import PriorClient

# The client, experiments, learner and Gymnasium are imported by the command that runs them, so
# `actionpriors --help` does not wait for them; tests/unit/test_cli_help.py keeps these in step
# with actionpriors.prior_use.PRIOR_USES and actionpriors.experiments.protocol.
PRIOR_USES = ("guided", "explore", "tie_break", "optimism", "prune")
PRIOR_USE = "guided"
PSEUDOCOUNT_TOTAL = 1.0

app = typer.Typer(help="Action priors: learners and experiments.", no_args_is_help=True, add_completion=False)


@app.callback()
def callback() -> None:
    """Action priors: learners that explore with priors from a shared store."""


def main() -> None:
    """The `actionpriors` script: every failure is one `error:` line and exit code 2 (usage)."""
    try:
        code = app(standalone_mode=False)
    except typer.TyperException as exc:  # Click's usage errors, as Typer ships them
        if type(exc).__name__ == "NoArgsIsHelpError":  # `actionpriors` alone: the help
            typer.echo(exc.format_message(), err=True)
            raise SystemExit(2) from None
        typer.echo(f"error: {' '.join(exc.format_message().split())} (see `actionpriors --help`)", err=True)
        raise SystemExit(exc.exit_code) from None
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        raise SystemExit(1) from None
    raise SystemExit(code or 0)


def _fail(message: str) -> NoReturn:
    """Refuse the command line: one `error:` line, exit code 2."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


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
    replay: Annotated[
        Path | None,
        typer.Option(
            help="A results.json to rerun: its seed and size, against the priors it recorded "
            "(the same store, domains and versions); writes to --out (default: beside it, in replay/)."
        ),
    ] = None,
    keep: Annotated[
        bool,
        typer.Option(
            "--keep", help="With --store-url, keep the run's domains (a later --replay needs them)."
        ),
    ] = False,
    prior_use: Annotated[
        str | None,
        typer.Option(help=f"How learners use the prior: {', '.join(PRIOR_USES)} (default: {PRIOR_USE})."),
    ] = None,
    pseudocount_per_action: Annotated[
        float | None,
        typer.Option(
            help="alpha0 of each action of the run's domains (the paper's: 1), "
            f"instead of a pseudocount of {PSEUDOCOUNT_TOTAL:g} in total over the actions."
        ),
    ] = None,
    episodes: Annotated[int | None, typer.Option(min=1, help="Episodes per learning run.")] = None,
    tasks: Annotated[int | None, typer.Option(min=1, help="Held-out tasks (or the tasks learned).")] = None,
    repeats: Annotated[int | None, typer.Option(min=1, help="Runs per held-out task.")] = None,
) -> None:
    """Run one experiment: results as CSV, JSON and PNG, and a table on stdout."""
    from actionpriors.client import PriorClient
    from actionpriors.embedded import embedded_store
    from actionpriors.experiments import EXPERIMENTS
    from actionpriors.experiments.protocol import Context, ReplayError, SizesError
    from actionpriors.prior_use import PriorUse

    if name == "list":
        for known in EXPERIMENTS.values():
            typer.echo(f"{known.name:<11} {known.summary}")
        return
    chosen = EXPERIMENTS.get(name)
    if chosen is None:
        _fail(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    passed = {"--prior-use": prior_use, "--pseudocount-per-action": pseudocount_per_action}
    refused = [flag for flag, value in passed.items() if value is not None and flag not in chosen.options]
    if refused:
        reason = "it sets how its priors are used itself"
        _fail(f"{name} does not take {' '.join(refused)}: {reason}")
    recorded = None
    overrides = {
        size: value
        for size, value in (("episodes", episodes), ("tasks", tasks), ("repeats", repeats))
        if value is not None
    }
    if replay is not None:
        if overrides:
            _fail("--replay takes its sizes from the results.json: drop the size options")
        recorded = _recorded_run(replay, name)
        seed, quick = recorded["seed"], recorded["quick"]
        prior_use = recorded.get("prior_use", prior_use)
        pseudocount_per_action = recorded.get("pseudocount_per_action", pseudocount_per_action)
        store_url = store_url or next((p["store"] for p in recorded["priors"]), None)
        out = out or replay.parent / "replay"
    prior_use = (prior_use or PRIOR_USE) if "--prior-use" in chosen.options else None
    if prior_use is not None and prior_use not in PRIOR_USES:
        _fail(f"unknown prior use {prior_use!r}; known: {', '.join(PRIOR_USES)}")
    if pseudocount_per_action is not None and not pseudocount_per_action > 0:
        _fail(f"--pseudocount-per-action must be positive, not {pseudocount_per_action:g}")
    try:
        for extra in chosen.extras:
            require_extra(extra, f"the {name} experiment")
    except MissingExtraError as exc:
        _fail(str(exc))
    started = time.perf_counter()
    with ExitStack() as stack:
        url = store_url or stack.enter_context(embedded_store())
        client = stack.enter_context(PriorClient(base_url=url, api_key=api_key))
        if store_url or recorded is not None:
            _check_store(client, replaying=recorded is not None)
        context = Context(
            client,
            out or Path("results") / name,
            seed,
            quick,
            cast(PriorUse | None, prior_use),
            pseudocount_per_action,
            recorded,
            overrides,
        )
        if store_url and not keep and recorded is None:  # a replay uses the recorded run's domains
            stack.callback(_delete_domains, client, context.domains)
        try:
            report = chosen.run(context)
        except ReplayError as exc:
            _fail(f"cannot replay {replay}: {exc}")
        except SizesError as exc:
            _fail(f"{name}: {exc}")
        except PriorStoreError as exc:  # a store that refuses the run's key, or stops answering
            _fail(f"{name}: the store at {client.base_url} refused the run: {exc}")
    typer.echo(report.table)
    typer.echo(f"\n{name} took {time.perf_counter() - started:.1f} s; wrote:")
    for path in report.files:
        typer.echo(f"  {path}")


def _recorded_run(path: Path, name: str) -> dict:
    """The results.json to replay, refused with exit code 2 unless it is a run of `name`."""
    try:
        recorded = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        _fail(f"cannot read {path}: {exc}")
    needed = {"run_id", "seed", "quick", "priors"}
    if not isinstance(recorded, dict) or recorded.get("experiment") != name or not needed <= set(recorded):
        _fail(f"{path} is not the results.json of a recorded {name!r} run")
    return recorded


def _check_store(client: PriorClient, replaying: bool) -> None:
    """Refuse a store that does not answer, or refuses the key, before the run starts."""
    try:
        client.info()
    except AuthenticationError as exc:
        hint = "pass one with --api-key or PRIORSTORE_API_KEY"
        _fail(f"the store at {client.base_url} refused the key ({exc}); {hint}")
    except PriorStoreError as exc:
        if replaying:
            _fail(
                f"the store that served the recorded priors, {client.base_url}, does not answer "
                f"({exc}); pass --store-url to replay against a copy of it"
            )
        _fail(f"the store at {client.base_url} does not answer ({exc}); is it running?")


def _delete_domains(client: PriorClient, names: list[str]) -> None:
    """A run on a shared store leaves nothing behind unless --keep (its names are its own)."""
    left = []
    for domain in dict.fromkeys(names):
        try:
            client.delete_domain(domain)
        except NotFoundError:  # named but never created
            pass
        except PriorStoreError as exc:  # e.g. a key without the admin role: say what remains
            left.append(f"{domain} ({exc.type})")
    if left:
        typer.echo(f"warning: could not delete the run's domains: {', '.join(left)}", err=True)
