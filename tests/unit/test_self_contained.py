"""The repository explains itself: no tracked file points to a document outside it."""

import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
THIS = Path(__file__).resolve().relative_to(ROOT).as_posix()  # its own examples are not hits

# The team's starting design and style notes lived in a folder beside the repository, in
# capitals (the repository's own docs/design.md is in lower case, and docs/ links to it as
# design.md); the paper is cited by its title, never by a file of that folder.
OUTSIDE = re.compile(r"(?<![\w/])(?-i:DESIGN\.md|STYLE\.md)|\.\./shared|shared folder|"
                     r"reference/0\d\d_", re.IGNORECASE)


def _tracked_text_files():
    names = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    for name in names:
        path = ROOT / name
        if path.suffix in {".py", ".md", ".toml", ".txt", ".cfg", ".yml", ".yaml", ""} \
                and path.is_file():
            yield name, path.read_text(errors="replace")


def test_no_file_refers_to_a_document_outside_the_repository():
    hits = [f"{name}:{number}: {line.strip()}"
            for name, text in _tracked_text_files()
            for number, line in enumerate(text.splitlines(), 1)
            if OUTSIDE.search(line) and name != THIS]
    assert not hits, "\n".join(hits)


def test_the_pattern_catches_an_outside_reference():
    assert OUTSIDE.search("see DESIGN.md 4.2")
    assert OUTSIDE.search("the ../shared/reference/000_x.txt paper")
    assert not OUTSIDE.search("see docs/design.md#coupling")
    assert not OUTSIDE.search("[the design](design.md#coupling)")
