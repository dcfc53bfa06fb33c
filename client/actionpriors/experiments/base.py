"""What an experiment is to the CLI: a name, a one-line summary, and a run function."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from actionpriors.experiments.protocol import Context


@dataclass(frozen=True)
class Report:
    """What a finished run shows the user: its results table and the files it wrote."""

    table: str
    files: list[Path]


#: The options that say how learners use their prior; an experiment that sets its own refuses them.
PRIOR_OPTIONS = frozenset({"--prior-use", "--pseudocount-per-action"})


@dataclass(frozen=True)
class Experiment:
    name: str
    summary: str
    run: Callable[[Context], Report]
    options: frozenset[str] = PRIOR_OPTIONS  # which of PRIOR_OPTIONS the run honours
    extras: tuple[str, ...] = ()  # the optional extras it needs (`actionpriors.extras.EXTRA_MODULES`)
