"""Every relative link in the README and docs/ resolves: to a file that exists and, with an
`#anchor`, to a heading of that file (GitHub's slugs). The sections the code cites exist."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def prose(page: Path) -> str:
    """The page without its fenced blocks: a `# comment` in a shell block is not a heading."""
    return FENCE.sub("", page.read_text())


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    return {slug(h) for h in re.findall(r"^#{1,6} (.+)$", prose(page), re.M)}


def relative_links(page: Path) -> list[str]:
    return [t for t in LINK.findall(prose(page)) if not re.match(r"[a-z][a-z0-9+.-]*:", t)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_points_at_a_file_and_a_heading(page: Path) -> None:
    links = relative_links(page)
    assert links, page
    for target in links:
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        assert file.is_file(), (page.name, target)
        if anchor:
            assert anchor in anchors(file), (page.name, target)


def test_the_design_has_the_sections_the_code_cites() -> None:
    found = anchors(ROOT / "docs" / "design.md")
    for section in ("The math", "Storage", "Layers", "The v1 HTTP surface", "Errors"):
        assert slug(section) in found, section


def test_the_slugs_follow_github() -> None:
    assert slug("The paper's three claims (`claims`)") == "the-papers-three-claims-claims"
    assert slug("What is guaranteed, and how it is tested") == "what-is-guaranteed-and-how-it-is-tested"


def test_every_setting_a_user_sets_has_a_row_in_the_settings_table() -> None:
    """`UI_SOCKET` and `WORKERS` are set by `priorstore serve` for its own processes."""
    from priorstore.settings import Settings

    table = (ROOT / "docs" / "operations.md").read_text()
    names = {name.upper() for name in Settings.model_fields} - {"UI_SOCKET", "WORKERS"}
    assert not {name for name in names if f"| `{name}` |" not in table}
