"""Prometheus metrics. With several workers, `serve` sets PROMETHEUS_MULTIPROC_DIR so that
every worker's counters add up on whichever worker answers the scrape."""

import os
from collections.abc import Iterator

from prometheus_client import CollectorRegistry, Counter, Histogram, generate_latest, multiprocess
from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.registry import REGISTRY, Collector
from sqlalchemy import Engine

from .store import domains

REQUESTS = Counter("priorstore_http_requests", "HTTP requests answered.", ["method", "route", "status"])
LATENCY = Histogram(
    "priorstore_http_request_duration_seconds",
    "Time to answer an HTTP request.",
    ["method", "route"],
    buckets=(0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1, 2.5, 5, 10, 30),
)
CONTRIBUTIONS_APPLIED = Counter("priorstore_contributions_applied", "Contributions applied.", ["kind"])
CONTRIBUTIONS_RETRACTED = Counter("priorstore_contributions_retracted", "Contributions retracted.")
ROWS_INGESTED = Counter("priorstore_rows_ingested", "Q-function rows and trajectory steps applied.")
DATABASE_ERRORS = Counter("priorstore_database_errors", "Requests that failed in the database.")


class DomainVersions(Collector):
    """Each domain's version, read from the database at scrape time (the same on every replica)."""

    def __init__(self, engine: Engine) -> None:
        self._engine = engine

    def collect(self) -> Iterator[Metric]:
        family = GaugeMetricFamily("priorstore_domain_version", "The domain's version.", labels=["domain"])
        with self._engine.connect() as conn:
            for name, version in domains.versions(conn):
                family.add_metric([name], version)
        yield family


def exposition(engine: Engine) -> bytes:
    """The /metrics page: process (or all workers') metrics, then the domains' versions."""
    if os.environ.get("PROMETHEUS_MULTIPROC_DIR"):
        registry = CollectorRegistry()
        multiprocess.MultiProcessCollector(registry)
        process_metrics = generate_latest(registry)
    else:
        process_metrics = generate_latest(REGISTRY)
    versions = CollectorRegistry(auto_describe=False)
    versions.register(DomainVersions(engine))
    return process_metrics + generate_latest(versions)
