"""HTML pieces of the study report: tables, the toolkit's Markdown tables, "not run" notes and
provenance blocks.

Every value is escaped here; only the HTML these helpers build is passed on as HTML. The
classes are Bootstrap 5's, which :class:`mne.Report` inlines into the saved file.
"""

from __future__ import annotations

import html
import json
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import pandas as pd

#: The CSS classes of every table of the report (Bootstrap, inlined by mne.Report).
TABLE_CLASSES = "table table-sm table-striped table-hover w-auto"

#: Rows of a provenance's input list shown before the rest is folded away.
SHOWN_INPUTS = 12


def esc(value: object) -> str:
    """``value`` as text, HTML-escaped; None and NaN as an empty cell."""
    if value is None or (isinstance(value, float) and value != value):
        return ""
    return html.escape(str(value))


def number(value: object, fmt: str = "{:.2f}", empty: str = "n/a") -> str:
    """A number formatted with ``fmt`` (``empty`` for None / NaN / text that is no number)."""
    try:
        value = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return empty
    return empty if value != value else fmt.format(value)


def table(
    rows: Sequence[Mapping[str, object]] | pd.DataFrame,
    *,
    columns: Sequence[str] | None = None,
    raw: Iterable[str] = (),
    caption: str | None = None,
    data_table: str | None = None,
) -> str:
    """An HTML table of ``rows`` (dicts or a DataFrame), cells escaped except the columns in
    ``raw`` (HTML built by these helpers); ``data_table`` names it for tests and styles."""
    if isinstance(rows, pd.DataFrame):
        rows = rows.to_dict("records")
    rows = list(rows)
    if columns is None:
        columns = list(dict.fromkeys(k for row in rows for k in row))
    raw = set(raw)
    name = f' data-table="{esc(data_table)}"' if data_table else ""
    head = "".join(f"<th>{esc(c)}</th>" for c in columns)
    body = "".join(
        "<tr>"
        + "".join(
            f"<td>{row.get(c, '') if c in raw else esc(row.get(c, ''))}</td>" for c in columns
        )
        + "</tr>"
        for row in rows
    )
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    return (
        f"<table class='{TABLE_CLASSES}'{name}>{cap}<thead><tr>{head}</tr></thead>"
        f"<tbody>{body}</tbody></table>"
    )


def facts(items: Iterable[tuple[str, object]]) -> str:
    """A two-column table of (name, value) pairs; values escaped."""
    body = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in items)
    return f"<table class='{TABLE_CLASSES}' data-table='facts'><tbody>{body}</tbody></table>"


def paragraph(text: str) -> str:
    return f"<p>{esc(text)}</p>"


def details(summary: str, body: str, *, open_: bool = False) -> str:
    """A folded block (``<details>``): ``summary`` is text, ``body`` HTML."""
    return f"<details{' open' if open_ else ''}><summary>{esc(summary)}</summary>{body}</details>"


def code(text: str) -> str:
    return f"<code>{esc(text)}</code>"


def not_run(what: str, commands: Sequence[str], *, step: str, why: str = "") -> str:
    """The plain "not run" of a step: what is missing and the command(s) that produce it."""
    lines = "".join(f"<pre class='mb-1'><code>{esc(c)}</code></pre>" for c in commands)
    why = f" {esc(why)}" if why else ""
    return (
        f"<div class='alert alert-secondary cogreward-not-run' data-step='{esc(step)}'>"
        f"<p><strong>Not run.</strong> {esc(what)}{why}</p>"
        f"<p class='mb-1'>To produce it:</p>{lines}</div>"
    )


# -- the Markdown the toolkit writes (summary.md, table2.md, improvement.md) ------------------
_BOLD = re.compile(r"\*\*(.+?)\*\*")


def _inline(text: str) -> str:
    return _BOLD.sub(r"<strong>\1</strong>", esc(text))


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_tables(text: str, *, data_table: str | None = None) -> str:
    """The toolkit's own Markdown (pipe tables, paragraphs, ``**bold**``) as HTML.

    Only what ``train-reward`` and ``bench-rl`` write is understood: a table is a block of
    lines starting with ``|`` whose second line is the ``|---|`` rule; every other block is a
    paragraph. Text is escaped first, so nothing in the file becomes markup but the bold.
    """
    out: list[str] = []
    blocks = re.split(r"\n\s*\n", text.strip())
    n_tables = 0
    for block in blocks:
        lines = [ln for ln in block.splitlines() if ln.strip()]
        if len(lines) >= 2 and all(ln.lstrip().startswith("|") for ln in lines):
            head, rule, *body = lines
            if not set(rule.replace("|", "").strip()) <= set("-: "):
                body = [rule, *body]
            name = f"{data_table}-{n_tables}" if data_table else None
            n_tables += 1
            attr = f' data-table="{esc(name)}"' if name else ""
            out.append(
                f"<table class='{TABLE_CLASSES}'{attr}><thead><tr>"
                + "".join(f"<th>{_inline(c)}</th>" for c in _cells(head))
                + "</tr></thead><tbody>"
                + "".join(
                    "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in _cells(ln)) + "</tr>"
                    for ln in body
                )
                + "</tbody></table>"
            )
        else:
            out.append(f"<p>{_inline(' '.join(ln.strip() for ln in lines))}</p>")
    return "\n".join(out)


# -- provenance ---------------------------------------------------------------------------------
def _versions(versions: Mapping[str, object]) -> str:
    return ", ".join(f"{k} {v}" for k, v in versions.items())


def provenance_block(records: Sequence[tuple[Path, Mapping]], *, shown_as: str) -> str:
    """The provenance of a section's inputs: for each record (its file, its JSON), the tool,
    command, version, seed, duration, parameters, package versions and the input files with
    their checksums. Records that share their tool, parameters and versions (one per
    recording of ``preprocess``) are summarised once, with every input file listed."""
    if not records:
        return "<p>No provenance record beside these inputs.</p>"
    groups: dict[str, list[tuple[Path, Mapping]]] = {}
    for path, rec in records:
        key = json.dumps(
            [rec.get("tool"), rec.get("parameters"), rec.get("versions")],
            sort_keys=True, default=str,
        )  # fmt: skip
        groups.setdefault(key, []).append((path, rec))
    parts = []
    for members in groups.values():
        path, rec = members[0]
        files = [str(p) for p, _ in members]
        where = files[0] if len(files) == 1 else f"{len(files)} files ({files[0]}, ...)"
        seeds = sorted({str(r.get("seed")) for _, r in members})
        durations = [r.get("duration_s") for _, r in members if r.get("duration_s") is not None]
        commands = sorted({str(r.get("command", "")) for _, r in members})
        items = [
            ("record", where),
            ("tool", f"{rec.get('tool', '?')} {rec.get('tool_version', '')}".strip()),
        ]
        if any(commands):
            items.append(
                ("command", commands[0] if len(commands) == 1 else f"{len(commands)} commands")
            )
        items.append(("seed", ", ".join(seeds)))
        if durations:
            total = sum(float(d) for d in durations)
            items.append(("duration", f"{total:.1f} s" + (" in all" if len(durations) > 1 else "")))
        if "cache_key" in rec:
            items.append(
                (
                    "config sha256",
                    ", ".join(sorted({str(r.get("config_sha256", "")) for _, r in members})),
                )  # fmt: skip
            )
        inputs = [i for _, r in members for i in r.get("inputs", [])]
        items.append(("input files", str(len(inputs))))
        body = facts(items)
        body += details(
            "parameters", f"<pre><code>{esc(json.dumps(rec.get('parameters', {}), indent=1))}"
            "</code></pre>",
        )  # fmt: skip
        body += f"<p class='small'>versions: {esc(_versions(rec.get('versions', {})))}</p>"
        if inputs:
            rows = [{"file": i.get("path", ""), "sha256": i.get("sha256", "")} for i in inputs]
            shown = table(rows[:SHOWN_INPUTS], columns=["file", "sha256"])
            rest = ""
            if len(rows) > SHOWN_INPUTS:
                rest = details(
                    f"all {len(rows)} input files",
                    table(rows, columns=["file", "sha256"]),
                )
            body += shown + rest
        parts.append(f"<div class='cogreward-provenance' data-of='{esc(shown_as)}'>{body}</div>")
    return "".join(parts)
