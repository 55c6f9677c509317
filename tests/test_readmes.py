"""Every README's ``## Layout`` section matches the tree: it names only paths that exist and
names every top-level module and folder of its package (so a layout cannot go stale silently).

Format: inside ``## Layout`` (up to the next ``## `` heading), a path is the first word of an
unindented line of a code block, or a backticked name in the first cell of a table row.
Paths are relative to the README's folder; ``__init__.py`` and the README itself are optional.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: READMEs that must have a layout section; any other README that has one is checked too.
WITH_LAYOUT = ("README.md", "policy/README.md", "server/README.md", "web/README.md")
NEVER_LISTED = {"README.md", "__init__.py", "__pycache__"}
UNTRACKED_AT_ROOT = {"data", "out", "test-artifacts"}  # .gitignore'd run outputs


def _readmes_with_layout() -> list[str]:
    found = {p.relative_to(ROOT).as_posix() for p in ROOT.glob("*/README.md")} | {"README.md"}
    return sorted(r for r in found if layout_section((ROOT / r).read_text()) is not None)


def layout_section(text: str) -> list[str] | None:
    """The lines of the ``## Layout`` section, or None when there is none."""
    lines = text.splitlines()
    starts = [i for i, line in enumerate(lines) if re.match(r"## Layout\b", line)]
    if not starts:
        return None
    body = lines[starts[0] + 1 :]
    ends = [i for i, line in enumerate(body) if line.startswith("## ")]
    return body[: ends[0]] if ends else body


def listed_paths(section: list[str]) -> list[str]:
    """The paths a layout section names (code-block first words, table first-cell names)."""
    paths: list[str] = []
    in_code = False
    for line in section:
        if line.startswith("```"):
            in_code = not in_code
        elif in_code and line.strip() and not line[0].isspace():
            paths.append(line.split()[0])
        elif not in_code and line.startswith("|"):
            first = line.strip("|").split("|")[0]
            paths += re.findall(r"`([^`\s]+)`", first)
    return paths


def _expected(folder: Path, root: bool) -> set[str]:
    names = set()
    for entry in folder.iterdir():
        name = entry.name
        if name.startswith(".") or name in NEVER_LISTED or name.endswith(".egg-info"):
            continue
        if root and (not entry.is_dir() or name in UNTRACKED_AT_ROOT):
            continue
        names.add(name)
    return names


def test_the_layout_parser_reads_code_blocks_and_tables() -> None:
    text = "# x\n## Layout\n\n```\na.py   one\n   b.py continued\nc/     two\n```\n"
    text += "| path | what |\n|---|---|\n| `d.py` | `not_a_path` |\n## Other\n```\ne.py\n```\n"
    section = layout_section(text)
    assert section is not None
    assert listed_paths(section) == ["a.py", "c/", "d.py"]


@pytest.mark.parametrize("readme", WITH_LAYOUT)
def test_these_readmes_have_a_layout_section(readme: str) -> None:
    assert layout_section((ROOT / readme).read_text()) is not None, f"{readme}: no ## Layout"


@pytest.mark.parametrize("readme", _readmes_with_layout())
def test_a_layout_names_only_paths_that_exist(readme: str) -> None:
    section = layout_section((ROOT / readme).read_text())
    assert section is not None
    folder = (ROOT / readme).parent
    missing = [p for p in listed_paths(section) if not (folder / p).exists()]
    assert missing == [], f"{readme} lists paths that do not exist: {missing}"


@pytest.mark.parametrize("readme", _readmes_with_layout())
def test_a_layout_names_every_top_level_module_and_folder(readme: str) -> None:
    section = layout_section((ROOT / readme).read_text())
    assert section is not None
    folder = (ROOT / readme).parent
    listed = {p.strip("/").split("/")[0] for p in listed_paths(section)}
    unlisted = sorted(_expected(folder, root=folder == ROOT) - listed)
    assert unlisted == [], f"{readme}'s layout does not mention {unlisted}"
