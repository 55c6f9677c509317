"""Every README's ``## Layout`` section matches the tree: it names only paths that exist and
names every top-level module and folder of its package (so a layout cannot go stale silently).

Format: inside ``## Layout`` (up to the next ``## `` heading), a path is the first word of an
unindented line of a code block, or a backticked name in the first cell of a table row.
Paths are relative to the README's folder; ``__init__.py`` and the README itself are optional.

An *entry* is a path with its description: a code-block line and the indented lines under it,
or a table row. In a package README (not the top-level one, whose folders have READMEs of
their own), the entry of a folder names the folder's files, one level deep:

* every file named in it (a word with a file extension, ``jobs.py``) exists in that folder;
* every file of the folder is named, by its name or, for a Python module, by its stem as a
  whole word (``models, engine`` names ``models.py`` and ``engine.py``);
* every subfolder is named as ``sub/``; a subfolder named with a parenthesised list,
  ``study/ (jobs.py, runs.py)``, is checked the same way against that list. Other subfolders
  (``routes/``) are only named.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
#: READMEs that must have a layout section; any other README that has one is checked too.
WITH_LAYOUT = (
    "README.md",
    "control/README.md",
    "policy/README.md",
    "server/README.md",
    "web/README.md",
)
NEVER_LISTED = {"README.md", "__init__.py", "__pycache__"}
UNTRACKED_AT_ROOT = {"data", "out", "test-artifacts"}  # .gitignore'd run outputs
FILE_WORD = re.compile(r"[\w.-]+\.(?:py|js|css|html|svg|mako|xml|json|toml|md)\b")
LISTED_SUBFOLDER = re.compile(r"([\w-]+)/\s*\(([^()]*)\)")


@dataclass(frozen=True)
class Entry:
    """One path of a layout (or several, for a table cell naming more) and its description."""

    paths: tuple[str, ...]
    text: str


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


def layout_entries(section: list[str]) -> list[Entry]:
    """The entries of a layout section: code-block lines with their indented continuation
    lines, and table rows (the backticked names of the first cell, the rest of the row)."""
    entries: list[Entry] = []
    in_code = False
    for line in section:
        if line.startswith("```"):
            in_code = not in_code
        elif in_code and line.strip() and not line[0].isspace():
            word, _, rest = line.partition(" ")
            entries.append(Entry((word,), rest))
        elif in_code and line.strip() and entries:
            entries[-1] = Entry(entries[-1].paths, entries[-1].text + " " + line.strip())
        elif not in_code and line.startswith("|"):
            first, _, rest = line.strip("|").partition("|")
            entries.append(Entry(tuple(re.findall(r"`([^`\s]+)`", first)), rest))
    return entries


def listed_paths(section: list[str]) -> list[str]:
    """The paths a layout section names (code-block first words, table first-cell names)."""
    return [path for entry in layout_entries(section) for path in entry.paths]


def folder_listings(folder: Path, text: str) -> dict[Path, str]:
    """The text that names the files of ``folder`` and of each subfolder given with a
    parenthesised list (``study/ (jobs.py, runs.py)``), by folder."""
    listings = {folder: LISTED_SUBFOLDER.sub(lambda m: f" {m.group(1)}/ ", text)}
    for match in LISTED_SUBFOLDER.finditer(text):
        listings[folder / match.group(1)] = match.group(2)
    return listings


def listing_problems(folder: Path, text: str) -> list[str]:
    """What a folder's listing gets wrong: named files that do not exist, files and
    subfolders that it does not name."""
    named_files = set(FILE_WORD.findall(text))
    words = set(re.findall(r"[\w-]+", text))
    absent = sorted(n for n in named_files if not (folder / n).is_file())
    problems = [f"{folder.name}/{name} does not exist" for name in absent]
    for entry in sorted(folder.iterdir()):
        name = entry.name
        if name.startswith(".") or name in NEVER_LISTED:
            continue
        if entry.is_dir() and not re.search(rf"(?<![\w/-]){re.escape(name)}/", text):
            problems.append(f"{folder.name}/{name}/ is not named")
        elif (
            entry.is_file()
            and name not in named_files
            and not (entry.suffix == ".py" and entry.stem in words)
        ):
            problems.append(f"{folder.name}/{name} is not named")
    return problems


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
    assert layout_entries(section)[0] == Entry(("a.py",), "  one b.py continued")


def test_a_folder_listing_names_files_by_name_or_stem_and_subfolders_with_their_lists(
    tmp_path: Path,
) -> None:
    (tmp_path / "study").mkdir()
    (tmp_path / "routes").mkdir()
    for name in ("models.py", "engine.py", "page.html", "study/jobs.py", "study/runs.py"):
        (tmp_path / name).write_text("")
    complete = "models, engine (SQLite), page.html, routes/, study/ (jobs.py, runs)"
    assert all(listing_problems(f, t) == [] for f, t in folder_listings(tmp_path, complete).items())
    stale = "models, gone.py, study/ (jobs.py)"
    found = [p for f, t in folder_listings(tmp_path, stale).items() for p in listing_problems(f, t)]
    assert set(found) == {
        f"{tmp_path.name}/engine.py is not named",
        f"{tmp_path.name}/gone.py does not exist",
        f"{tmp_path.name}/page.html is not named",
        f"{tmp_path.name}/routes/ is not named",
        "study/runs.py is not named",
    }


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


@pytest.mark.parametrize("readme", [r for r in _readmes_with_layout() if r != "README.md"])
def test_a_package_layout_names_the_files_of_each_folder_it_lists(readme: str) -> None:
    section = layout_section((ROOT / readme).read_text())
    assert section is not None
    base = (ROOT / readme).parent
    problems = [
        f"{readme}: {problem}"
        for entry in layout_entries(section)
        for path in entry.paths
        if path.endswith("/") and (base / path).is_dir()
        for folder, text in folder_listings(base / path.rstrip("/"), entry.text).items()
        for problem in listing_problems(folder, text)
    ]
    assert problems == [], "\n".join(problems)
