"""Every relative link in the project's Markdown (README, docs/, the packages' READMEs) points at a file or
folder that exists."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")  # [text](target)
FENCE = re.compile(r"^```.*?^```", re.MULTILINE | re.DOTALL)  # code blocks hold no links


def _markdown_files() -> list[Path]:
    files = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    for package in ("framework", "methods", "backbones", "experiments", "scripts"):
        files += sorted((ROOT / package).rglob("*.md"))
    return [f for f in files if f.is_file()]


def _broken_links(path: Path) -> list[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    broken = []
    for target in LINK.findall(text):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):  # URLs, mailto:, anchors
            continue
        local = target.split("#", 1)[0]
        if not (path.parent / local).exists():
            broken.append(target)
    return broken


def test_relative_links_in_the_markdown_resolve() -> None:
    files = _markdown_files()
    assert len(files) > 10 and ROOT / "docs" / "training.md" in files
    broken = {str(f.relative_to(ROOT)): links for f in files if (links := _broken_links(f))}
    assert broken == {}, f"links to missing files: {broken}"


def test_a_missing_target_is_reported(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    (tmp_path / "there.md").write_text("x")
    page.write_text(
        "[ok](there.md) [anchor](there.md#a) [web](https://example.org/x) [gone](missing.md#b)\n"
        "```\n[in code](nowhere.md)\n```\n"
    )
    assert _broken_links(page) == ["missing.md#b"]
