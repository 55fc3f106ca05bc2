"""Put the six sections on one :class:`mne.Report` and write it, atomically, with its
provenance beside it."""

from __future__ import annotations

import time
from pathlib import Path

from cogdata import io as cio
from cogdata.dataset import Dataset
from cogdata.errors import DatasetError
from cogdata.provenance import provenance
from cogdata.safety import check_output, check_writable

from . import markup
from .context import FILLED, NOT_RUN, Context, Section
from .dataset import cleaning_section, dataset_section
from .erp import erp_section, labels_section
from .results import bench_section, model_section

TOOL = "cogreward report"

#: The sections, in page order.
SECTIONS = (dataset_section, cleaning_section, erp_section, labels_section, model_section,
            bench_section)  # fmt: skip


def provenance_path(out: Path) -> Path:
    """Where the provenance of the report at ``out`` goes: ``<stem>_provenance.json``."""
    return Path(out).with_name(f"{Path(out).stem}_provenance.json")


def check_out(out: Path, inputs: list[Path], root: Path) -> None:
    """Refuse an output that is no ``.html`` file, overlaps an input, or would replace a file
    that ``cogreward report`` did not write (recognised by its provenance)."""
    out = Path(out)
    if out.suffix.lower() != ".html":
        raise DatasetError(out, "--out must name an .html file (e.g. report.html)")
    if out.is_dir():
        raise DatasetError(out, "--out is a folder: name the .html file to write in it")
    check_output(out, inputs, allowed=[root / "derivatives"])
    if out.exists():
        prov = provenance_path(out)
        tool = None
        if prov.is_file():
            try:
                tool = cio.read_json(prov).get("tool")
            except DatasetError:
                tool = None
        if tool != TOOL:
            raise DatasetError(
                out, f"exists and was not written by `{TOOL}` (no {prov.name} naming it): "
                "choose another --out or remove the file",
            )  # fmt: skip
    check_writable(out)


def _overview(sections: list[Section]) -> str:
    rows = [{"section": s.title, "state": s.status + (f": {s.note}" if s.note else ""),
             "finding": s.finding, "reads": ", ".join(s.inputs)} for s in sections]  # fmt: skip
    return markup.table(rows, data_table="overview") + markup.paragraph(
        "Every section shows the provenance of its inputs (the provenance JSON written beside "
        "them: files with checksums, parameters, versions, seed); a step without output says "
        "'Not run' with the command that produces it."
    )


def _add(report, section: Section, figures: list) -> None:
    for item in section.items:
        tags = tuple(dict.fromkeys((section.key, *item["tags"])))
        if item["kind"] == "html":
            report.add_html(item["html"], title=item["title"], section=section.title, tags=tags)
        elif item["kind"] == "image":
            report.add_image(item["path"], title=item["title"], caption=item["caption"],
                             section=section.title, tags=tags)  # fmt: skip
        else:
            report.add_figure(item["figure"], title=item["title"], caption=item["caption"],
                              section=section.title, tags=tags, image_format="png")  # fmt: skip
            figures.append(item["figure"])


def build_report(
    root: str | Path,
    out: str | Path,
    *,
    bench_rl: str | Path | None = None,
    model: str | Path | None = None,
    progress: bool = True,
) -> dict:
    """Write the study report of a dataset (and optionally its reward model and benchmark).

    Parameters
    ----------
    root : path-like
        The dataset root (its ``derivatives/`` hold the cleaning, ERP and label outputs).
    out : path-like
        The ``.html`` file to write; ``<stem>_provenance.json`` is written beside it.
    bench_rl : path-like | None
        A ``cogreward bench-rl`` output folder (section 6).
    model : path-like | None
        A ``cogreward train-reward`` output folder (section 5).
    progress : bool
        Show one progress bar over the sections.

    Returns
    -------
    dict
        ``out``, ``provenance``, ``sections`` ({title: state}) and ``size_mb``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import mne
    from tqdm.auto import tqdm

    started = time.perf_counter()
    root, out = Path(root), Path(out)
    dataset = Dataset(root)  # refuses a folder that is no dataset, naming the file
    model = None if model is None else Path(model)
    bench = None if bench_rl is None else Path(bench_rl)
    for option, folder in (("--model", model), ("--bench-rl", bench)):
        if folder is not None and not folder.is_dir():
            raise DatasetError(folder, f"{option}: no such folder: pass the command's --out")
    check_out(out, [p for p in (root, model, bench) if p is not None], root)
    ctx = Context(root=root, dataset=dataset, out=out, model=model, bench=bench)
    sections = []
    for build in tqdm(SECTIONS, desc="report", unit="section", disable=not progress):
        sections.append(build(ctx))
    name = dataset.description.get("Name", root.name)
    report = mne.Report(title=f"Study report: {name}", verbose=False)
    report.add_html(_overview(sections), title="What this report holds", section="Overview",
                    tags=("overview",))  # fmt: skip
    figures: list = []
    try:
        for section in sections:
            _add(report, section, figures)
    finally:
        for fig in figures:
            plt.close(fig)
    with cio.atomic_path(out) as tmp:
        html_tmp = tmp.with_name(tmp.name + ".html")  # mne.Report needs the extension
        try:
            report.save(html_tmp, overwrite=True, open_browser=False, verbose=False)
            html_tmp.replace(tmp)
        finally:
            html_tmp.unlink(missing_ok=True)
    states = {s.title: s.status for s in sections}
    record = provenance(
        tool=TOOL, inputs=ctx.inputs.paths, root=root, seed=None,
        parameters={"root": str(root), "model": None if model is None else str(model),
                    "bench_rl": None if bench is None else str(bench), "out": str(out),
                    "sections": states},
        duration_s=time.perf_counter() - started,
    )  # fmt: skip
    record["outputs"] = {"report": out.name}
    prov = cio.write_json(provenance_path(out), record)
    return {
        "out": out, "provenance": prov, "sections": states,
        "filled": [t for t, s in states.items() if s == FILLED],
        "not_run": [t for t, s in states.items() if s == NOT_RUN],
        "size_mb": out.stat().st_size / 1e6,
    }  # fmt: skip
