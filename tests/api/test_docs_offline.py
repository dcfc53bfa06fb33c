"""The interactive docs load nothing from another origin: every script, style and image of
/docs and /redoc comes from the store itself (a page that fetches from a CDN breaks offline
and tells a third party who reads the docs)."""

import re
from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from priorstore.app import create_app
from priorstore.settings import Settings

ASSET = re.compile(r'(?:src|href)="([^"]+)"')
REMOTE_LOAD = re.compile(r'src\s*[:=]\s*["\']https?://|url\(["\']?https?://|@import\s+["\']https?://')


@pytest.fixture
def docs(tmp_path: Path) -> Iterator[TestClient]:
    settings = Settings(database_url=f"sqlite:///{tmp_path / 'store.sqlite'}", access_log=False)
    with TestClient(create_app(settings)) as client:
        yield client


@pytest.mark.parametrize("page", ["/docs", "/redoc"])
def test_the_docs_and_every_asset_they_load_reference_no_other_origin(docs: TestClient, page: str) -> None:
    html = docs.get(page)
    assert html.status_code == 200
    assets = ASSET.findall(html.text)
    assert assets and all(asset.startswith("/") and not asset.startswith("//") for asset in assets)
    assert "https://" not in html.text and "http://" not in html.text.replace(str(docs.base_url), "")
    for asset in assets:
        body = docs.get(asset)
        assert body.status_code == 200, asset
        if not asset.endswith(".png"):
            assert REMOTE_LOAD.search(body.text) is None, (asset, REMOTE_LOAD.search(body.text))
