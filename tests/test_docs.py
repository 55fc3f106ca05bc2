"""The user guide's sources (no Sphinx build: ``make docs`` builds it, warnings as errors).

The Markdown pages are for users on any machine: none may name a folder of one machine. Every
``cogreward`` subcommand has its page in ``docs/commands/``, generated from the parser and
listed in the commands' table of contents, every schema is on the schemas page, and every
example opens with the title and paragraph sphinx-gallery needs.
"""

from __future__ import annotations

import argparse
import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: Prefixes of folders that exist on one machine only (Linux and macOS homes, scratch, a
#: Windows drive, the development checkout).
MACHINE_PATHS = ("/work/", "/home/", "/tmp/", "/Users/", "C:\\")


def _pages() -> list[Path]:
    skip = {"_build", "auto_examples", "gen_modules"}
    pages = [p for p in DOCS.rglob("*.md") if not skip & set(p.relative_to(DOCS).parts)]
    return sorted(pages) + [ROOT / "README.md"]


def _subcommands() -> list[str]:
    from cogreward.cli import build_parser

    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return sorted(sub.choices)


def machine_paths(text: str) -> list[str]:
    """``line: prefix`` for every line of ``text`` that names a folder of one machine."""
    return [f"{number}: {prefix}"
            for number, line in enumerate(text.splitlines(), 1)
            for prefix in MACHINE_PATHS if prefix in line]  # fmt: skip


def test_pages_name_no_folder_of_one_machine():
    pages = _pages()
    assert len(pages) > 10
    offenders = [
        f"{page.relative_to(ROOT)}:{hit}"
        for page in pages
        for hit in machine_paths(page.read_text(encoding="utf-8"))
    ]
    assert not offenders, "absolute paths of one machine (use placeholders such as OUT/):\n" + (
        "\n".join(offenders)
    )


def test_the_machine_path_check_reads_code_blocks_too():
    text = "Run\n\n```\ncogreward erp /home/me/dataset\n```\n\nor `C:\\data\\out`.\n"
    assert machine_paths(text) == ["4: /home/", "7: C:\\"]
    assert machine_paths("cogreward erp ROOT --out OUT/ (not a node's `/tmp`)") == []


def test_every_subcommand_has_a_generated_page():
    commands = _subcommands()
    assert {"simulate", "preprocess", "erp", "bench-rl"} <= set(commands)
    index = (DOCS / "commands" / "index.md").read_text(encoding="utf-8")
    toctree = re.search(r"```\{toctree\}\n(.*?)```", index, re.S).group(1).split()
    missing, unparsed, unlisted = [], [], []
    for name in commands:
        page = DOCS / "commands" / f"{name}.md"
        if not page.is_file():
            missing.append(name)
            continue
        text = page.read_text(encoding="utf-8")
        if not re.search(rf"```\{{argparse\}}\n(?::[a-z]+:.*\n)*:path: {re.escape(name)}\n", text):
            unparsed.append(name)
        if name not in toctree:
            unlisted.append(name)
        assert "**Reads**" in text and "**Writes**" in text, f"{page}: say what it reads and writes"
    assert not missing, f"no docs/commands/<name>.md for: {', '.join(missing)}"
    assert not unparsed, f"pages without their sphinx-argparse directive: {', '.join(unparsed)}"
    assert not unlisted, f"pages missing from docs/commands/index.md's toctree: {unlisted}"
    stale = {p.stem for p in (DOCS / "commands").glob("*.md")} - set(commands) - {"index"}
    assert not stale, f"pages of commands the parser does not have: {sorted(stale)}"


def test_every_schema_is_on_the_schemas_page():
    page = (DOCS / "guide" / "schemas.md").read_text(encoding="utf-8")
    schemas = sorted((ROOT / "schemas").glob("*.schema.json"))
    assert len(schemas) > 10
    missing = [s.name for s in schemas if f"../../schemas/{s.name}" not in page]
    assert not missing, f"schemas not included in docs/guide/schemas.md: {missing}"


@pytest.mark.parametrize("example", sorted((ROOT / "examples").glob("*.py")), ids=lambda p: p.name)
def test_examples_open_with_a_title_and_a_paragraph(example):
    doc = ast.get_docstring(ast.parse(example.read_text(encoding="utf-8")), clean=False)
    assert doc, f"{example.name}: sphinx-gallery needs a docstring with a title"
    lines = doc.strip("\n").splitlines()
    assert len(lines) > 3 and set(lines[1]) == {"="} and len(lines[1]) >= len(lines[0]), (
        f"{example.name}: the docstring must open with a title underlined by '='"
    )
    assert lines[2] == "" and lines[3].strip(), f"{example.name}: a paragraph after the title"
