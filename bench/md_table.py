"""A Markdown table, the form the load model's figures are pasted into docs/ in."""

from collections.abc import Sequence


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def store_name(store: str) -> str:
    """How a table names a store: `sqlite` and `postgres` as a reader spells them."""
    return {"sqlite": "SQLite", "postgres": "PostgreSQL"}[store]
