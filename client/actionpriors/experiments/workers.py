"""Running an experiment's independent jobs in worker processes, with one progress bar."""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Sequence
from typing import TypeVar

from actionpriors.experiments.protocol import progress

JobT = TypeVar("JobT")
ResultT = TypeVar("ResultT")


def run_all(run: Callable[[JobT], ResultT], jobs: Sequence[JobT], workers: int, desc: str) -> list[ResultT]:
    """``run`` of each job, in order: in this process when ``workers`` <= 1, else in that many
    forked workers (``run`` and the jobs must pickle; results come back in job order)."""
    with progress(len(jobs), desc) as bar:
        if workers <= 1:
            results = []
            for job in jobs:
                results.append(run(job))
                bar.update()
            return results
        with multiprocessing.get_context("fork").Pool(workers) as pool:
            results = []
            for result in pool.imap(run, jobs):
                results.append(result)
                bar.update()
            return results
