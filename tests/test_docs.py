"""The README and docs/ keep their promises: every relative link resolves (file and heading), every
`passivity-cbf …` command and option they show exists in the CLI, the README stays short, and CI runs the
README's two commands."""

import argparse
import re
from pathlib import Path

import pytest

from app.cli import build_parser

ROOT = Path(__file__).resolve().parent.parent
PAGES = [p for p in (ROOT / "README.md", ROOT / "CHANGELOG.md") if p.exists()] + sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
SETUP_AND_SERVE = "bash scripts/setup.sh && scripts/python -m app.cli serve"
TEST_COMMAND = "scripts/python -m pytest"


def anchors(page: Path) -> set[str]:
    """GitHub's heading anchors: lower case, punctuation dropped (hyphens and underscores kept), spaces to hyphens;
    repeated headings get -1, -2, …"""
    seen: dict[str, int] = {}
    out = set()
    in_code = False
    for line in page.read_text().splitlines():
        if line.startswith("```"):
            in_code = not in_code
        if in_code or not line.startswith("#"):
            continue
        text = re.sub(r"`|\*", "", line.lstrip("#").strip())
        slug = re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def links(page: Path) -> list[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)  # links inside code blocks are not links
    return [target for target in LINK.findall(text) if not re.match(r"[a-z]+:", target)]


def subcommands() -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_the_pages_exist_and_link_each_other():
    names = {p.name for p in PAGES}
    assert {"README.md", "CHANGELOG.md", "guarantees.md", "web-app.md", "studies.md", "speed.md",
            "architecture.md"} <= names  # fmt: skip
    readme_links = {Path(t.split("#")[0]).name for t in links(ROOT / "README.md")}
    assert names - {"README.md"} <= readme_links, "the README links every docs page and the changelog"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page):
    broken = []
    for target in links(page):
        path, _, anchor = target.partition("#")
        file = (page.parent / path).resolve() if path else page
        if not file.exists():
            broken.append(f"{target}: no file {file.relative_to(ROOT) if file.is_relative_to(ROOT) else file}")
        elif anchor and file.suffix == ".md" and anchor not in anchors(file):
            broken.append(f"{target}: no heading #{anchor} in {file.name}")
    assert not broken, f"{page.name}: " + "; ".join(broken)


def shown_commands(page: Path) -> list[tuple[str, list[str]]]:
    """Each `passivity-cbf NAME …` (or `-m app.cli NAME …`) in the page's code, with the options it passes."""
    text = page.read_text()
    code = [line for block in re.findall(r"```\w*\n(.*?)```", text, flags=re.S) for line in block.splitlines()]
    code += re.findall(r"`([^`\n]+)`", re.sub(r"```.*?```", "", text, flags=re.S))
    found = []
    for snippet in code:
        for m in re.finditer(r"(?:passivity-cbf|-m app\.cli) ([a-z][\w-]*)((?:(?!passivity-cbf|&&|\|).)*)", snippet):
            found.append((m.group(1), re.findall(r"(?<![\w-])(--[a-z][\w-]*)", m.group(2))))
    return found


def test_every_command_and_option_the_docs_show_exists_in_the_cli():
    commands = subcommands()
    assert {"serve", "run", "sweep", "bench", "paper"} <= {name for name, _ in shown_commands(ROOT / "README.md")}
    unknown = []
    for page in PAGES:
        for name, options in shown_commands(page):
            if name not in commands:
                unknown.append(f"{page.name}: passivity-cbf {name}")
                continue
            known = commands[name]._option_string_actions
            unknown += [f"{page.name}: passivity-cbf {name} {o}" for o in options if o not in known]
    assert not unknown, "not in the CLI: " + "; ".join(sorted(set(unknown)))


def test_the_readme_is_short_and_ci_runs_its_two_commands():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    blocks = re.findall(r"```bash\n(.*?)```", readme, flags=re.S)
    assert SETUP_AND_SERVE in [b.strip() for b in blocks] and TEST_COMMAND in [b.strip() for b in blocks]
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert "bash scripts/setup.sh" in ci and TEST_COMMAND in ci
