"""The dashboard in a real browser: Debian's chromium, driven by Playwright, against a real
`priorstore serve` holding real submissions. A user follows the store to a domain, an
observation, a past version and a diff, and every number on the pages is the API's; the
browser asks nothing of any other origin; keys and scopes hold as on the API; a bad URL gets
the error page with the API's status.

Set DASHBOARD_SCREENSHOTS to a folder to keep a screenshot of each page type there (the
README's come from this test: `DASHBOARD_SCREENSHOTS=docs/dashboard`).
"""

import os
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

import httpx
import numpy as np
import pytest
from playwright.sync_api import Browser, Locator, Page, sync_playwright

from actionpriors.encoders import Occupancy8Encoder
from actionpriors.envs.mazes import NoiseMaze
from actionpriors.solver import value_iteration

from ..support import running_server

CHROMIUM = "/usr/bin/chromium"
ACTIONS = ["N", "S", "E", "W"]


@pytest.fixture(scope="module")
def chromium() -> Iterator[Browser]:
    """Debian's chromium (browser builds cannot be downloaded here), for this module only.

    Not pytest-playwright's `browser` and `page`: their Playwright lives for the whole
    session, and the sync API keeps an event loop running in the main thread while it does,
    so every asyncio test after it fails ("cannot be called from a running event loop").
    """
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM)
        yield browser
        browser.close()


def _seed_store(base: str) -> None:
    """Two domains; `maze` holds the optimal Q of five tasks (goals) in one noise maze,
    keyed by the paper's occupancy encoder and tagged by task, and one of them is retracted."""
    encoder = Occupancy8Encoder()
    with httpx.Client(base_url=base, timeout=30) as http:
        for name in ("maze", "other"):
            body = {"name": name, "actions": ACTIONS, "encoder": encoder.name}
            http.post("/v1/domains", json=body).raise_for_status()
        for task in range(5):
            world = NoiseMaze(maze_seed=3, task_seed=task)
            model = world.tabular_model()
            q = value_iteration(model.next_state, model.reward, model.terminal)[world.start_cells]
            keys = [encoder.keys(world.all_observations())[c] for c in world.start_cells]
            body = {
                "observations": keys,
                "q": q.tolist(),
                "tags": {"task": str(task)},
                "label": f"goal {task}",
            }
            http.post("/v1/domains/maze/q-functions", json=body).raise_for_status()
        http.delete("/v1/domains/maze/contributions/2").raise_for_status()
        body = {"observations": keys[:5], "q": [[1, 0, 0, 0]] * 5}
        http.post("/v1/domains/other/q-functions", json=body).raise_for_status()


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    database = tmp_path_factory.mktemp("dashboard") / "store.sqlite"
    with running_server(f"sqlite:///{database}") as base:
        _seed_store(base)
        yield base


@pytest.fixture
def watched(chromium: Browser, store: str) -> Iterator[Page]:
    """A page of its own, failing the test if it asked any other origin for anything."""
    context = chromium.new_context(viewport={"width": 1280, "height": 720})
    page = context.new_page()
    asked: list[str] = []
    page.on("request", lambda request: asked.append(request.url))
    yield page
    context.close()
    foreign = [url for url in asked if not url.startswith(f"{store}/")]
    assert asked and not foreign


def _shot(page: Page, name: str) -> None:
    folder = os.environ.get("DASHBOARD_SCREENSHOTS")
    if folder:
        Path(folder).mkdir(parents=True, exist_ok=True)
        # Where this machine keeps the test's files is nobody's business in a README.
        private = page.locator('[data-field="database"], [data-field="url"]')
        page.screenshot(path=str(Path(folder) / f"{name}.png"), mask=[private])


def _api(store: str, path: str, **params: object) -> dict:
    response = httpx.get(f"{store}{path}", params=params, timeout=30)  # type: ignore[arg-type]
    response.raise_for_status()
    return response.json()


def _prior(store: str, key: str, **params: object) -> dict:
    return _api(store, "/v1/domains/maze/priors", obs=key, **params)


def _follow(page: Page, target: Locator) -> None:
    """Click a link or a form button and wait for the page it loads: a read of the page right
    after a bare click can still see the old one, or none."""
    with page.expect_navigation():
        target.click()


def _numbers(page: Page, column: str) -> list[float]:
    return [
        float(v)
        for v in page.eval_on_selector_all(f"#alpha [data-{column}]", f"e => e.map(x => x.dataset.{column})")
    ]


def test_a_user_follows_the_store_down_to_a_diff_and_every_number_is_the_apis(
    watched: Page, store: str
) -> None:
    page = watched
    page.goto(f"{store}/")  # `/` sends a visitor to the dashboard
    assert page.url == f"{store}/ui"
    listed = {d["name"]: d for d in _api(store, "/v1/domains")["domains"]}
    for name, domain in listed.items():
        row = page.locator(f'#domains tr[data-domain="{name}"]')
        for field in ("version", "n_observations", "n_contributions"):
            assert row.locator(f'[data-field="{field}"]').inner_text() == str(domain[field])
    assert page.locator("#facts").inner_text().count(_api(store, "/v1/info")["database"]) == 1
    _shot(page, "store")

    _follow(page, page.get_by_role("link", name="maze", exact=True))
    maze = listed["maze"]
    assert page.locator('dd[data-field="version"]').inner_text() == str(maze["version"])
    assert page.locator("#read").get_attribute("data-observations") == str(maze["n_observations"])
    ledger = _api(store, "/v1/domains/maze/contributions")["contributions"]
    ids = page.eval_on_selector_all("#ledger tr[data-id]", "e => e.map(x => Number(x.dataset.id))")
    assert ids == [c["id"] for c in ledger]  # every contribution, the retracted one too
    assert "at version 6" in page.locator('#ledger tr[data-id="2"]').inner_text()
    _shot(page, "domain")

    _follow(page, page.locator("table.certainty").first.locator("a").first)
    key = page.locator('input[name="key"]').input_value()
    now = _prior(store, key)
    assert page.locator("#prior").get_attribute("data-known") == "true"
    assert _numbers(page, "mean") == now["priors"][0]
    page.locator('input[name="seed"]').fill("11")
    _follow(page, page.get_by_role("button", name="apply"))
    assert _numbers(page, "sample") == _prior(store, key, mode="sample", seed=11)["priors"][0]
    _shot(page, "observation")

    page.locator('input[name="as_of"]').fill("2")  # a past version, through the filter form
    _follow(page, page.get_by_role("button", name="apply"))
    assert "as_of=2" in page.url and f"key={quote(key, safe='')}" in page.url
    past = _prior(store, key, as_of=2)
    assert page.locator("#prior").get_attribute("data-version") == "2"
    assert _numbers(page, "mean") == past["priors"][0] != now["priors"][0]

    # The diff: the current version against itself without task 3.
    version = maze["version"]
    page.goto(f"{store}/ui/domains/maze/diff?from={version}&as_of={version}&exclude_tag=task:3")
    before = _api(store, "/v1/domains/maze/snapshot", as_of=version)
    after = _api(store, "/v1/domains/maze/snapshot", as_of=version, exclude_tag="task:3")
    distance = _distances(before, after)
    moved = page.locator("#moved tr[data-key]")
    assert page.locator("#summary").get_attribute("data-moved") == str(
        sum(d > 1e-12 for d in distance.values())
    )
    top = moved.first
    assert float(top.get_attribute("data-distance") or "nan") == pytest.approx(
        max(distance.values()), abs=1e-12
    )
    assert distance[top.get_attribute("data-key") or ""] == pytest.approx(max(distance.values()), abs=1e-12)
    assert top.locator("svg").count() == 2  # both bar charts, side by side
    _shot(page, "diff")

    page.goto(f"{store}/ui/domains/maze/map?world=actionpriors/NoiseMaze-v1&seed=3")
    assert page.locator("#map-summary").get_attribute("data-version") == str(version)
    assert page.locator("figure.map svg line").count() > 0  # arrows in the free cells
    _shot(page, "map")

    page.goto(f"{store}/ui/domains/maze/observations?key=never-seen")
    assert page.locator("#prior").get_attribute("data-known") == "false"
    assert _numbers(page, "mean") == _prior(store, "never-seen")["priors"][0]


def _distances(before: dict, after: dict) -> dict[str, float]:
    """Total variation between the means of two API snapshots, for every observation."""
    alpha0 = np.asarray(before["alpha0"])
    a = dict(zip(before["observations"], np.asarray(before["alpha"]), strict=True))
    b = dict(zip(after["observations"], np.asarray(after["alpha"]), strict=True))
    out = {}
    for key in set(a) | set(b):
        mean_a, mean_b = (x / x.sum() for x in (a.get(key, alpha0), b.get(key, alpha0)))
        out[key] = float(0.5 * np.abs(mean_a - mean_b).sum())
    return out


@pytest.mark.parametrize(
    ("path", "api_path"),
    [
        ("/ui/domains/nope", "/v1/domains/nope"),
        ("/ui/domains/maze?as_of=999", "/v1/domains/maze/snapshot?as_of=999"),
        ("/ui/domains/maze?exclude_tag=no-colon", "/v1/domains/maze/snapshot?exclude_tag=no-colon"),
        ("/ui/domains/maze/observations?key=k&as_of=-1", "/v1/domains/maze/priors?obs=k&as_of=-1"),
        ("/ui/domains/bad%20name", "/v1/domains/bad%20name/snapshot"),
    ],
)
def test_a_malformed_url_gets_the_error_page_with_the_apis_status(
    watched: Page, store: str, path: str, api_path: str
) -> None:
    response = watched.goto(f"{store}{path}")
    expected = httpx.get(f"{store}{api_path}").status_code
    assert response is not None and response.status == expected and 400 <= expected < 500
    assert watched.locator("h1.error").get_attribute("data-status") == str(expected)
    assert watched.locator("#message").inner_text()
    if path == "/ui/domains/maze?as_of=999":
        _shot(watched, "error")


def test_with_keys_a_page_needs_one_and_a_scoped_key_sees_only_its_domain(
    chromium: Browser, tmp_path: Path
) -> None:
    with running_server(f"sqlite:///{tmp_path / 'keyed.sqlite'}", "--require-auth") as base:
        with httpx.Client(base_url=base, timeout=30) as http:
            admin = _bootstrap_admin(tmp_path)
            http.headers["Authorization"] = f"Bearer {admin}"
            for name in ("maze", "secret"):
                http.post("/v1/domains", json={"name": name, "actions": ACTIONS}).raise_for_status()
            scoped = http.post("/v1/keys", json={"role": "reader", "domain": "maze"}).json()["key"]
        context = chromium.new_context(viewport={"width": 1280, "height": 720})
        page = context.new_page()
        asked: list[str] = []
        page.on("request", lambda request: asked.append(request.url))

        response = page.goto(f"{base}/ui")
        assert response is not None and response.status == 401
        assert "maze" not in page.content() and "secret" not in page.content()
        assert page.goto(f"{base}/ui/domains/secret").status == 401  # type: ignore[union-attr]
        _shot(page, "sign-in")

        page.locator('input[name="key"]').fill("ps_00000000_not-a-key")
        _follow(page, page.get_by_role("button", name="sign in"))
        assert "not valid" in page.locator("#message").inner_text()

        page.goto(f"{base}/ui/sign-in")
        page.locator('input[name="key"]').fill(scoped)
        _follow(page, page.get_by_role("button", name="sign in"))
        assert page.url == f"{base}/ui"
        assert page.locator("#domains tr[data-domain]").all_inner_texts()[0].startswith("maze")
        assert page.locator("#domains tr[data-domain]").count() == 1
        assert "secret" not in page.content()
        assert page.goto(f"{base}/ui?q=sec").ok and "secret" not in page.content()  # type: ignore[union-attr]
        assert page.goto(f"{base}/ui/domains/maze").status == 200  # type: ignore[union-attr]
        assert page.goto(f"{base}/ui/domains/secret").status == 403  # type: ignore[union-attr]

        (cookie,) = context.cookies()
        assert cookie["httpOnly"] and cookie["sameSite"] == "Strict" and cookie["value"] == scoped
        assert not any(scoped in url for url in asked)  # the key never travels in a URL
        assert page.evaluate("document.cookie") == ""  # nor can a script read it
        _follow(page, page.get_by_role("button", name="sign out"))
        assert page.goto(f"{base}/ui").status == 401 and context.cookies() == []  # type: ignore[union-attr]
        context.close()


def _bootstrap_admin(tmp_path: Path) -> str:
    """The first admin key, made by the CLI as an operator would (`--require-auth` refuses
    the API without one)."""
    import subprocess

    from ..support import PRIORSTORE

    made = subprocess.run(
        [
            str(PRIORSTORE),
            "keys",
            "create",
            "--role",
            "admin",
            "--database-url",
            f"sqlite:///{tmp_path / 'keyed.sqlite'}",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    return next(word for word in made.stdout.split() if word.startswith("ps_"))
