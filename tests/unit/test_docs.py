"""The user guide is complete where it can be checked against the code.

- its table of scene keys is the one generated from the declarations
  (``coordinator.run.scene.keys_table``, also ``inflatables scenes --keys``);
- it names every command and every option of the command line;
- every relative link and anchor of the README and the docs resolves.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from coordinator.cli import _parser
from coordinator.run.scene import keys_table, scene_schema

ROOT = Path(__file__).resolve().parents[2]
GUIDE = ROOT / "docs" / "user-guide.md"
BEGIN, END = "<!-- scene-keys:begin -->", "<!-- scene-keys:end -->"


def _table(text: str) -> str:
    start, end = text.index(BEGIN) + len(BEGIN), text.index(END)
    return text[start:end].strip()


def test_the_guides_table_of_scene_keys_is_the_generated_one():
    assert _table(GUIDE.read_text()) == keys_table().strip(), (
        "docs/user-guide.md's table of scene keys is stale: paste `inflatables scenes "
        "--keys` between its scene-keys markers")


def test_the_generated_table_lists_every_key_once_per_section():
    table = keys_table()
    for model in ("stokes", "potential", "uniform"):
        for section, keys in scene_schema(model).items():
            for key in keys:
                assert f"| `{key}` |" in table, (section, key)
    rows = re.findall(r"^\| `([a-z_0-9]+)` \|", table, flags=re.MULTILINE)
    assert "t_end" in rows and rows.count("t_end") == 1


def _options(parser: argparse.ArgumentParser, prefix: str = "") -> set[str]:
    found = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                found.add(f"{prefix}{name}")
                found |= _options(sub, f"{prefix}{name} ")
        else:
            found |= {f"{prefix}{option}" for option in action.option_strings
                      if option.startswith("--") and option != "--help"}
    return found


def test_the_guide_names_every_command_and_option():
    text = GUIDE.read_text()
    missing = sorted(entry for entry in _options(_parser())
                     if entry.split()[-1] not in text)
    assert missing == []


def test_the_check_of_options_sees_a_missing_one():
    parser = argparse.ArgumentParser()
    commands = parser.add_subparsers()
    commands.add_parser("frobnicate").add_argument("--never-documented")
    assert _options(parser) == {"frobnicate", "frobnicate --never-documented"}


def _anchor(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def test_every_relative_link_and_anchor_resolves():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
    anchors = {page.resolve(): {_anchor(line.lstrip("#")) for line in page.read_text()
                                .splitlines() if line.startswith("#")} for page in pages}
    broken = []
    for page in pages:
        for target in re.findall(r"\]\(([^)\s]+)\)", page.read_text()):
            if re.match(r"[a-z]+:", target):
                continue
            path, _, anchor = target.partition("#")
            resolved = (page.parent / path).resolve() if path else page.resolve()
            if not resolved.exists():
                broken.append(f"{page.name}: {target}")
            elif anchor and resolved in anchors and anchor not in anchors[resolved]:
                broken.append(f"{page.name}: {target}")
    assert broken == []


def conflict_markers(text: str) -> list[int]:
    """The lines (1-based) of ``text`` that are merge-conflict markers."""
    return [number for number, line in enumerate(text.splitlines(), 1)
            if line.startswith(("<<<<<<< ", ">>>>>>> ")) or line == "======="]


def test_no_document_holds_a_merge_conflict():
    """A merge left unresolved in a document fails here, not in a reader's browser (a
    merged branch once left two in docs/design.md: lines 95-107 and 1575-1589)."""
    for path in [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]:
        assert conflict_markers(path.read_text()) == [], path.relative_to(ROOT)
    assert conflict_markers("a\n<<<<<<< HEAD\nb\n=======\nc\n>>>>>>> main\n") == [2, 4, 6]
