"""What an experiment leaves: bars that are lower bounds say so, and a run on a shared store
deletes its domains unless --keep."""

from pathlib import Path

import matplotlib.pyplot as plt
import pytest
from typer.testing import CliRunner

from actionpriors.cli import app
from actionpriors.client import PriorClient
from actionpriors.embedded import embedded_store
from actionpriors.experiments import plots


def drawn_figure(monkeypatch: pytest.MonkeyPatch, **kwargs) -> plt.Figure:  # type: ignore[no-untyped-def]
    """Draw with plots.bars and hand back the figure it would have saved."""
    figures: list[plt.Figure] = []
    monkeypatch.setattr(plots, "_save", lambda fig, path: figures.append(fig) or path)
    plots.bars(Path("unused.png"), title="t", ylabel="episodes", **kwargs)
    return figures[0]


@pytest.mark.parametrize("grouped", [False, True])
def test_a_lower_bound_bar_is_hatched_and_shows_the_share_reached(
    monkeypatch: pytest.MonkeyPatch, grouped: bool
) -> None:
    labels = ["Q-learning", "eps-QPAP"] * 2 if grouped else ["a", "b", "c", "d"]
    groups = ["4 actions", "4 actions", "32 actions", "32 actions"] if grouped else None
    fig = drawn_figure(
        monkeypatch,
        labels=labels,
        means=[100.0, 90.0, 400.0, 380.0],
        sds=[5.0, 5.0, 1.0, 1.0],
        groups=groups,
        reached=[1.0, 1.0, 0.433, 0.9],
    )
    ax = fig.axes[0]
    by_height = {round(p.get_height()): p for p in ax.patches}
    assert by_height[100].get_hatch() is None and by_height[90].get_hatch() is None
    assert by_height[400].get_hatch() == "//" and by_height[380].get_hatch() == "//"
    notes = sorted(t.get_text() for t in ax.texts)
    assert notes == ["43% reached", "90% reached"]
    assert "lower bound" in ax.get_xlabel()
    plt.close(fig)


def test_bars_where_every_run_got_there_carry_no_mark(monkeypatch: pytest.MonkeyPatch) -> None:
    fig = drawn_figure(monkeypatch, labels=["a", "b"], means=[1.0, 2.0], sds=[0, 0], reached=[1.0, 1.0])
    ax = fig.axes[0]
    assert all(p.get_hatch() is None for p in ax.patches) and not ax.texts and not ax.get_xlabel()
    plt.close(fig)


@pytest.mark.parametrize("keep", [False, True])
def test_a_store_url_run_deletes_its_domains_unless_keep(tmp_path: Path, keep: bool) -> None:
    with embedded_store(tmp_path / "store") as url, PriorClient(base_url=url) as client:
        client.ensure_domain("someone-elses", ["N", "S"])
        args = ["experiment", "priors-map", "--quick", "--store-url", url, "--out", str(tmp_path / "out")]
        result = CliRunner().invoke(app, [*args, "--keep"] if keep else args)
        assert result.exit_code == 0, result.output
        names = [d.name for d in client.list_domains()]
    assert "someone-elses" in names
    run_domains = [n for n in names if n.startswith("priors-map")]
    assert bool(run_domains) is keep
