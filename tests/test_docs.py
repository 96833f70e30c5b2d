"""The README and the docs pages, checked without building the site (``make docs`` builds it
strictly in CI): the README's relative links point at files, the numbers of its headline table are
on the docs pages it summarises, every command names a real Makefile target, console script and
script, and every training command of README and docs composes as written."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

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


PAGES = sorted((ROOT / "docs").rglob("*.md"))
TRAIN_COMMAND = re.compile(r"(?:python\s+scripts/train\.py|rltorch-train|make\s+train\s+ARGS=[\"']?)\s*(.*)")


def train_overrides(text: str) -> list[str] | None:
    """The overrides of a training command line, or None where it is not one / holds a placeholder."""
    match = TRAIN_COMMAND.search(text)
    if match is None:
        return None
    tokens = match.group(1).strip().strip("\"'").split()
    if any(token.startswith("--") or "..." in token or "<" in token for token in tokens):
        return None  # Hydra's own flags (--help, --cfg), placeholders (<run_dir>, key=value ...)
    overrides = [t for t in tokens if t != "-m" and "=" in t]
    if any(t.startswith("resume=") for t in overrides):
        return None
    return [first_of_sweep(t) for t in overrides]


def first_of_sweep(override: str) -> str:
    """``seed=0,1,2`` -> ``seed=0`` (a multirun's first job); lists and Optuna's ranges stay whole."""
    key, value = override.split("=", 1)
    if value.startswith("[") or "(" in value:
        return override
    return f"{key}={value.split(',')[0]}"


@pytest.mark.slow
def test_every_training_command_in_the_readme_and_the_docs_composes():
    """Each ``scripts/train.py`` / ``rltorch-train`` line of a code block or span composes as
    written (every group option exists, every key is declared, every value has its type):
    the command a reader copies at least starts."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from rltorch.training import compose_config

    commands, failures = 0, []
    for path in [README, *PAGES]:
        for text in code_text(path.read_text()):
            overrides = train_overrides(text)
            if overrides is None:
                continue
            commands += 1
            try:
                compose_config(overrides, return_hydra_config=True)
            except (HydraException, OmegaConfBaseException, ValueError) as error:
                failures.append(f"{path.relative_to(ROOT)}: {text.strip()}: {str(error).splitlines()[0]}")
    assert commands >= 40, commands
    assert not failures, "\n".join(failures)


def test_every_script_make_target_and_console_command_in_the_docs_exists():
    targets, scripts = make_targets(), console_scripts()
    missing = set()
    for path in PAGES:
        for text in code_text(path.read_text()):
            missing |= {
                f"make {t}"
                for t in re.findall(r"(?:^|&&)\s*make\s+([a-z][\w-]*)", text.strip())
                if t not in targets
            }
            missing |= {n for n in re.findall(r"(?:^|\s)(rltorch-[a-z]+)", text) if n not in scripts}
            missing |= {p for p in re.findall(r"(scripts/[\w./-]+\.py)", text) if not (ROOT / p).is_file()}
    assert not missing, f"{sorted(missing)} named in docs/ do not exist"


def test_the_training_page_names_every_config_option():
    """docs/training.md lists the options of every config group: a new env, algorithm, model,
    logger or preset is named there (the list a reader scans first)."""
    text = (ROOT / "docs" / "training.md").read_text()
    conf = ROOT / "rltorch" / "conf"
    missing = [
        f"{group}={path.stem}"
        for group in ("env", "algo", "approximator", "actor", "model", "logger", "experiment")
        for path in sorted((conf / group).glob("*.yaml"))
        if not re.search(rf"\b{re.escape(path.stem)}\b", text)
    ]
    assert not missing, f"docs/training.md does not name {missing}"
