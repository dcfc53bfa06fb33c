"""DATABASE_URL: every common spelling of PostgreSQL reaches the one installed driver
(psycopg 3), and anything else is refused with what is accepted, never with the URL itself."""

import pytest
from pydantic import ValidationError

from priorstore.settings import Settings


@pytest.mark.parametrize("scheme", ["postgres", "postgresql", "postgresql+psycopg"])
def test_postgresql_spellings_mean_psycopg_3(scheme: str) -> None:
    url = Settings(database_url=f"{scheme}://me:pw@db.local:5433/priors").database_url
    assert url == "postgresql+psycopg://me:pw@db.local:5433/priors"


@pytest.mark.parametrize("url", ["sqlite:///./data/s.sqlite", "sqlite:////var/s.sqlite", "sqlite://"])
def test_sqlite_urls_are_kept_as_given(url: str) -> None:
    assert Settings(database_url=url).database_url == url


@pytest.mark.parametrize(
    "url",
    ["mysql://me:pw@h/db", "notaurl", "postgresql+psycopg2://me:pw@h/db", "sqlite:relative", "sqlite://x"],
)
def test_other_urls_are_refused_without_repeating_them(url: str) -> None:
    with pytest.raises(ValidationError) as refused:
        Settings(database_url=url)
    message = refused.value.errors()[0]["msg"]
    assert "sqlite:///" in message and "pw" not in message
