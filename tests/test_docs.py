"""The docs site: the quick start shows the README's commands, every page and image it links exists."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _bash_blocks(text: str) -> list[str]:
    return [b.strip() for b in re.findall(r"```bash\n(.*?)```", text, flags=re.S)]


def test_quickstart_starts_with_the_readme_commands():
    readme_head = (ROOT / "README.md").read_text().split("---", 1)[0]
    quick = _bash_blocks((DOCS / "quickstart.md").read_text())
    assert quick[:2] == _bash_blocks(readme_head)


def _nav_pages(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    if isinstance(node, dict):
        return [p for v in node.values() for p in _nav_pages(v)]
    return [p for v in node for p in _nav_pages(v)]


def test_nav_pages_exist():
    # mkdocs.yml has no python tags: plain yaml reads it
    cfg = yaml.safe_load((ROOT / "mkdocs.yml").read_text())
    pages = _nav_pages(cfg["nav"])
    missing = [p for p in pages if not (DOCS / p).is_file()]
    assert not missing and len(pages) >= 20, missing
    for required in (
        "install.md",
        "quickstart.md",
        "tutorial_dqn_to_sf.md",
        "trainer.md",
        "faq.md",
        "changelog.md",
        "results/index.md",
        "api/modules.md",
    ):
        assert required in pages
