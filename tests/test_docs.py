"""The README, checked without building the site (``make docs`` builds it strictly in CI): its
relative links point at files, its commands name real Makefile targets, console scripts and
scripts, and the numbers of its headline table are on the docs pages it summarises."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")
CODE_BLOCK = re.compile(r"```[^\n]*\n(.*?)```", re.S)
CODE_SPAN = re.compile(r"`([^`\n]+)`")
NUMBER = re.compile(r"-?\d[\d,]*(?:\.\d+)?")


def readme() -> str:
    return README.read_text()


def code_text(markdown: str) -> list[str]:
    """Every line of the fenced blocks and every inline code span, comments dropped."""
    blocks = CODE_BLOCK.findall(markdown)
    rest = CODE_BLOCK.sub("", markdown)
    lines = [line.split("#", 1)[0] for block in blocks for line in block.splitlines()]
    return lines + CODE_SPAN.findall(rest)


def make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return set(re.findall(r"^([A-Za-z][\w-]*):", text, re.M))


def console_scripts() -> set[str]:
    return set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"])


def test_readme_relative_links_point_at_files():
    links = [target for target in LINK.findall(readme()) if not re.match(r"[a-z]+:", target)]
    assert links, "the README links into the docs"
    missing = []
    for target in links:
        path = target.split("#", 1)[0]
        if path and not (ROOT / path).exists():
            missing.append(target)
    assert not missing, f"README links to missing files: {missing}"


def test_readme_commands_name_real_targets_scripts_and_files():
    targets, scripts = make_targets(), console_scripts()
    seen = {"make": set(), "console": set(), "script": set()}
    for text in code_text(readme()):
        for target in re.findall(r"(?:^|\s)make\s+([A-Za-z][\w-]*)", text):
            seen["make"].add(target)
        for name in re.findall(r"(?:^|\s)(rltorch-[a-z]+)", text):
            seen["console"].add(name)
        for path in re.findall(r"python\s+(scripts/\S+\.py)", text):
            seen["script"].add(path)
    assert seen["make"] >= {"train", "test"}, seen
    assert not seen["make"] - targets, f"no such Makefile target: {seen['make'] - targets}"
    assert not seen["console"] - scripts, f"no such console script: {seen['console'] - scripts}"
    missing = {path for path in seen["script"] if not (ROOT / path).is_file()}
    assert not missing, f"no such script: {missing}"


def test_headline_numbers_are_on_a_docs_page():
    """No fact in two places: the headline table summarises the pages, so each row's numbers must be
    found together on one docs page (a changed result is changed on its page, and this test says
    where the README is stale)."""
    section = re.search(r"\[start:headline\][^\n]*\n(.*?)\n[^\n]*\[end:headline\]", readme(), re.S)
    assert section, "README.md has the headline section the docs include"
    rows = [line for line in section.group(1).splitlines() if line.startswith("|")][2:]
    assert rows
    pages = {path.name: path.read_text() for path in (ROOT / "docs").glob("*.md")}
    stale = []
    for row in rows:
        cells = row.strip("|").split("|")[1:3]  # the rltorch and reference columns
        numbers = set(NUMBER.findall(" ".join(CODE_SPAN.sub("", cell) for cell in cells)))
        if not any(all(number in text for number in numbers) for text in pages.values()):
            stale.append((row.split("|")[1].strip(), sorted(numbers)))
    assert not stale, f"headline rows whose numbers no docs page holds together: {stale}"
