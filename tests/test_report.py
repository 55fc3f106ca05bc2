"""``cogreward report``: one self-contained HTML file of a study, rendered in headless Chromium.

Each test builds small real inputs (the tiny simulated dataset, one recording cleaned, the ERP
and labels on the raw recordings, the conftest's small reward model, a 150-step benchmark) and
opens the report in Debian's Chromium (``tests/browser.py``) with every request that is not a
local file refused: the sections are there in order, every image decodes, nothing is fetched.
The slow truth test runs the whole chain on a small simulated dataset and checks that what the
report says equals the simulator's truth.
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pandas as pd
import pytest
from browser import chromium_page
from hostile import error_lines, run_cli, tree_digest

from cogdata import Dataset, RecordingKey
from cogdata.schemas_io import check_json
from cogreward.cli import main

pytest.importorskip("matplotlib")

#: The report's sections, in page order.
SECTIONS = ["Overview", "1. Dataset", "2. Cleaning", "3. ERP statistics", "4. Labels",
            "5. Reward model", "6. Driving benchmark"]  # fmt: skip
DAY_RUN1 = {"subject": "01", "task": "emergencybraking", "acq": "day", "run": 1}


def render(path: Path) -> dict:
    """Open the report in headless Chromium, refusing every request but local files; return
    what the page shows."""
    refused: list[str] = []

    def route(r):
        if r.request.url.startswith(("file:", "data:")):
            r.continue_()
        else:
            refused.append(r.request.url)
            r.abort()

    with chromium_page() as page:
        page.route("**/*", route)
        page.goto(path.absolute().as_uri())
        page.wait_for_load_state("load")
        shown = page.evaluate(
            """() => ({
            sections: [...document.querySelectorAll('.accordion-item.section')].map(
                d => d.querySelector('.accordion-header a').textContent.trim()),
            images: [...document.images].map(i => ({alt: i.alt, complete: i.complete,
                                                   width: i.naturalWidth})),
            sources: [...document.querySelectorAll('[src], link[href]')].map(
                e => e.getAttribute('src') || e.getAttribute('href')),
            notRun: [...document.querySelectorAll('.cogreward-not-run')].map(
                d => [d.dataset.step, d.innerText]),
            links: [...document.querySelectorAll('a.cogreward-recording-report')].map(
                a => a.getAttribute('href')),
            tables: [...document.querySelectorAll('table[data-table]')].map(t => [
                t.dataset.table,
                [...t.rows].map(r => [...r.cells].map(c => c.textContent.trim()))]),
            text: document.body.innerText,
        })"""
        )
    shown["refused"] = refused
    tables: dict[str, list[dict]] = {}
    for name, (head, *rows) in shown.pop("tables"):
        tables.setdefault(name, [dict(zip(head, row, strict=False)) for row in rows])
    shown["tables"] = tables
    return shown


def check_page(shown: dict) -> None:
    """What every report must be: all sections in order, every image decoded, nothing
    fetched from outside the file."""
    assert shown["sections"] == SECTIONS
    assert shown["images"], "no image at all (the MNE logo is one)"
    for img in shown["images"]:
        assert img["complete"] and img["width"] > 0, img
    assert shown["refused"] == []
    assert all(s.startswith(("data:", "#")) for s in shown["sources"]), shown["sources"]


@pytest.fixture(scope="module")
def study(tiny_root, tmp_path_factory) -> Path:
    """The tiny dataset's two day sessions (active run 1, passive run 2), 30 s each."""
    root = tmp_path_factory.mktemp("report") / "dataset"
    shutil.copytree(tiny_root, root)
    for p in root.glob("sub-01/*/*acq-night*"):
        p.unlink()
    scans = root / "sub-01" / "sub-01_scans.tsv"
    scans.write_text("".join(line for line in scans.read_text().splitlines(True)
                             if "acq-night" not in line))  # fmt: skip
    return root


@pytest.fixture(scope="module")
def cleaned(study) -> Path:
    """Day run 1 cleaned with its MNE report (7 ICA components); run 2 left uncleaned."""
    from analysis.preprocess.config import load_config
    from analysis.preprocess.runner import preprocess_recording

    config = load_config(overrides={"ica": {"n_components": 7}})
    outcome = preprocess_recording(str(study), DAY_RUN1, config, report=True)
    assert outcome.status == "done", outcome.error
    return study


@pytest.fixture(scope="module")
def erp_done(cleaned) -> Path:
    """`erp` (100 permutations) and `labels` on the raw recordings."""
    root = str(cleaned)
    assert main(["erp", root, "--source", "raw", "--n-permutations", "100", "--no-spatial",
                 "-q"]) == 0  # fmt: skip
    assert main(["labels", root, "--source", "raw", "-q"]) == 0
    return cleaned


@pytest.fixture(scope="module")
def bench_done(tmp_path_factory) -> Path:
    """A 150-step benchmark of vanilla TD3 on braking (image track)."""
    pytest.importorskip("highway_env")
    from rl_tiny import tiny_preset

    from rl_demo import bench

    out = tmp_path_factory.mktemp("report-bench") / "bench"
    bench.run_benchmark(out, preset=tiny_preset(), methods=["vanilla"], scenarios=["braking"],
                        progress=False)  # fmt: skip
    return out


def test_raw_dataset_report_says_not_run_with_the_commands(tiny_copy, tmp_path, capsys):
    out = tmp_path / "report.html"
    assert main(["report", str(tiny_copy), "--out", str(out), "-q"]) == 0
    said = capsys.readouterr().out
    assert "1 of 6 sections filled" in said and str(out) in said
    shown = render(out)
    check_page(shown)
    steps = dict(shown["notRun"])
    assert sorted(steps) == ["bench", "cleaning", "erp", "labels", "model"]
    root = str(tiny_copy)
    assert f"cogreward preprocess {root}" in steps["cleaning"]
    assert f"cogreward erp {root}" in steps["erp"]
    assert f"cogreward labels {root}" in steps["labels"]
    assert "cogreward train-reward FRAMES --out MODEL" in steps["model"]
    assert "cogreward bench-rl --out BENCH" in steps["bench"]
    # the dataset section, from the loader: one subject, four sessions, the simulator's trials
    truth = pd.read_csv(tiny_copy / "derivatives/simulation/recordings.tsv", sep="\t")
    assert f"trials\t{int(truth['n_trials'].sum())} (" in shown["text"]
    assert "subjects\t1: 01" in shown["text"] and "recordings\t4" in shown["text"]
    prov = json.loads((tmp_path / "report_provenance.json").read_text())
    assert check_json(prov, "provenance") == []
    assert prov["tool"] == "cogreward report"
    assert any(i["path"] == "derivatives/simulation/simulation.json" for i in prov["inputs"])
    assert main(["report", str(tiny_copy), "--out", str(out), "-q"]) == 0  # replaces its own


def test_cleaning_section_and_the_recording_report(cleaned, tmp_path):
    """Cleaned recording: bad channels with their criterion beside the simulator's, a link
    that reaches its MNE report; the uncleaned one says not run. The MNE report shows its bad
    channels as a table (channel, reason, measure), no escaped JSON, and the measure says what
    the simulator did (artifacts.tsv): the broadband-noisy T8 far above the median channel,
    AF7 bridged to F5."""
    out = tmp_path / "out" / "report.html"
    assert main(["report", str(cleaned), "--out", str(out), "-q"]) == 0
    shown = render(out)
    check_page(shown)
    assert "2. Cleaning\tpartial: 1 recording(s) not cleaned" in shown["text"]
    (link,) = shown["links"]
    target = (out.parent / link).resolve()
    key = RecordingKey(**DAY_RUN1)
    report_path, log_path = (
        key.derivative_path(cleaned, "cogpipe", suffix=s, extension=e, description="clean")
        for s, e in (("report", ".html"), ("log", ".json"))
    )
    assert target == report_path.resolve() and target.is_file()
    assert "cleaning" not in dict(shown["notRun"])  # partial, not "not run"
    run1, run2 = shown["tables"]["cleaning"]
    assert run1["true bad channels (simulation)"] == "T8,AF7"  # the simulator's, day run 1
    assert run1["bad channels (criterion)"].startswith("AF7 (bridged to F5); T8 (high-freq")
    assert run2["bad channels (criterion)"] == "not run"
    assert run2["MNE report"] == (f"cogreward preprocess {cleaned} --subjects 01 --tasks "
                                  "emergencybraking")  # fmt: skip
    page = render(target)
    assert page["refused"] == [] and all(i["width"] > 0 for i in page["images"])
    assert "&quot;" not in page["text"] and '"prior"' not in page["text"]
    found = {r["channel"]: (r["reason"], r["measure"]) for r in page["tables"]["bad-channels"]}
    log = json.loads(log_path.read_text())
    assert sorted(found) == sorted(log["bad_channels"]) == ["AF7", "T8"]
    assert "high-frequency noise" in found["T8"][0]
    low = float(re.search(r"1-45 Hz ([-+][\d.]+) dB", found["T8"][1]).group(1))
    assert low > 10.0, found["T8"]  # noisy: far above the median good channel
    assert found["AF7"][0] == "bridged" and "bridged to F5" in found["AF7"][1]


def test_erp_and_labels_sections(erp_done, tmp_path):
    out = tmp_path / "report.html"
    assert main(["report", str(erp_done), "--out", str(out), "-q"]) == 0
    shown = render(out)
    check_page(shown)
    stats = json.loads((erp_done / "derivatives/erp/stats.json").read_text())
    alts = [i["alt"] for i in shown["images"]]
    assert [a for a in alts if a.startswith("Figure: erp_")][:2] == ["Figure: erp_Cz",
                                                                      "Figure: erp_Pz"]  # fmt: skip
    assert sum(a.startswith("Figure: ") for a in alts) == len(stats["figures"])
    assert "Label measure by class" in alts
    summary = json.loads((erp_done / "derivatives/erp/labels.json").read_text())
    accuracy = summary["agreement_with_simulation"]["accuracy"]
    n = summary["agreement_with_simulation"]["n"]
    # the report's own confusion of labels.tsv with the simulator's trials, against labels'
    assert f"{100 * accuracy:.1f} % of {n} trials" in shown["text"]
    n_clusters = len(stats["cluster_test"]["clusters"]) + len(
        stats["paired_cluster_test"].get("clusters", []))  # fmt: skip
    assert f"all {n_clusters} clusters" in shown["text"]
    prov = json.loads((erp_done / "derivatives/erp/provenance.json").read_text())
    assert f"input files\t{len(prov['inputs'])}" in shown["text"]
    assert sorted(dict(shown["notRun"])) == ["bench", "model"]


def test_model_section_names_the_missing_control(erp_done, pair_model, tmp_path):
    """The model's table with its rows; a model trained without the shuffled-label control
    says so (not run, with the command) and the section is partial."""
    out = tmp_path / "report.html"
    assert main(["report", str(erp_done), "--model", str(pair_model), "--out", str(out),
                 "-q"]) == 0  # fmt: skip
    shown = render(out)
    check_page(shown)
    steps = dict(shown["notRun"])
    assert sorted(steps) == ["bench", "model-control"]
    assert "--shuffled-control" in steps["model-control"]
    summary = pd.read_csv(pair_model / "summary.csv")
    table = shown["tables"]["model-summary-0"]
    assert [r["Model"] for r in table] == list(summary["label"])
    assert [float(r["F1"]) for r in table] == list(summary["F1"])
    assert "5. Reward model\tpartial: no shuffled-label control" in shown["text"]


def test_bench_section_has_table2_and_the_reference_drivers(erp_done, bench_done, tmp_path):
    out = tmp_path / "report.html"
    assert main(["report", str(erp_done), "--bench-rl", str(bench_done), "--out", str(out),
                 "-q"]) == 0  # fmt: skip
    shown = render(out)
    check_page(shown)
    alts = [i["alt"] for i in shown["images"]]
    assert {"Figure: curves.png", "Figure: attention.png"} <= set(alts)
    table2 = pd.read_csv(bench_done / "table2.csv")
    rows = shown["tables"]["table2-0"]
    assert [(r["track"], r["scenario"], r["method"]) for r in rows] == list(
        table2[["track", "scenario", "method"]].itertuples(index=False, name=None))  # fmt: skip
    references = pd.read_csv(bench_done / "references.csv")
    assert [r["reference driver"] for r in shown["tables"]["table2-1"]] == list(
        references["driver"])  # fmt: skip
    assert sorted(dict(shown["notRun"])) == ["model"]


def test_every_section_filled(erp_done, pair_model, bench_done, tmp_path):
    out = tmp_path / "report.html"
    assert main(["report", str(erp_done), "--model", str(pair_model), "--bench-rl",
                 str(bench_done), "--out", str(out), "-q"]) == 0  # fmt: skip
    shown = render(out)
    check_page(shown)
    states = {r["section"]: r["state"] for r in shown["tables"]["overview"]}
    assert states == {
        "1. Dataset": "filled", "2. Cleaning": "partial: 1 recording(s) not cleaned",
        "3. ERP statistics": "filled", "4. Labels": "filled",
        "5. Reward model": "partial: no shuffled-label control", "6. Driving benchmark": "filled",
    }  # fmt: skip
    # every section shows the provenance of its inputs
    provenance = re.findall(r"^Provenance: (.+)$", shown["text"], flags=re.M)
    assert provenance == ["the dataset", "cleaning", "ERP statistics", "labels", "reward model",
                          "driving benchmark"]  # fmt: skip


def _broken_stats(ctx):
    (ctx["root"] / "derivatives/erp/stats.json").write_text('{"cluster_test": ')
    return [ctx["root"], "--out", ctx["tmp"] / "r.html"], "stats.json", "cogreward erp"


def _broken_figure(ctx):
    (ctx["root"] / "derivatives/erp/figures/erp_Cz.png").write_bytes(b"\x89PNG\r\n\x1a\nnope")
    return [ctx["root"], "--out", ctx["tmp"] / "r.html"], "erp_Cz.png", "cogreward erp"


def _figure_outside(ctx):
    """stats.json naming a figure outside derivatives/erp: refused, not embedded."""
    erp = ctx["root"] / "derivatives/erp"
    shutil.copy(erp / "figures/erp_Cz.png", ctx["tmp"] / "elsewhere.png")
    stats = json.loads((erp / "stats.json").read_text())
    stats["figures"]["erp_Cz"] = "../../../work/elsewhere.png"
    (erp / "stats.json").write_text(json.dumps(stats))
    return [ctx["root"], "--out", ctx["tmp"] / "r.html"], "elsewhere.png", "outside"


def _no_dataset(ctx):
    return [ctx["tmp"], "--out", ctx["tmp"] / "r.html"], "dataset_description.json", "root"


def _not_html(ctx):
    return [ctx["root"], "--out", ctx["tmp"] / "r.txt"], "r.txt", ".html"


def _foreign_out(ctx):
    (ctx["tmp"] / "notes.html").write_text("mine")
    return [ctx["root"], "--out", ctx["tmp"] / "notes.html"], "notes.html", "another --out"


def _not_a_model(ctx):
    return ([ctx["root"], "--model", ctx["root"] / "derivatives", "--out", ctx["tmp"] / "r.html"],
            "derivatives", "train-reward")  # fmt: skip


@pytest.mark.parametrize("case", [_broken_stats, _broken_figure, _figure_outside, _no_dataset,
                                  _not_html, _foreign_out, _not_a_model])  # fmt: skip
def test_bad_input_is_one_line(erp_done, tmp_path, capsys, case):
    """One line naming the file and the fix, exit 2, nothing written or changed."""
    root = tmp_path / "dataset"
    shutil.copytree(erp_done, root)
    work = tmp_path / "work"
    work.mkdir()
    args, names, fix = case({"root": root, "tmp": work})
    before = tree_digest(root, work)
    code, _, err = run_cli(["report", *args, "-q"], capsys)
    lines = error_lines(err)
    assert code == 2 and len(lines) == 1, err
    assert names in lines[0] and fix in lines[0], lines[0]
    assert tree_digest(root, work) == before


@pytest.mark.slow
@pytest.mark.truth
def test_full_chain_report_tells_the_simulators_truth(tmp_path):
    """simulate -> preprocess -> erp -> labels -> export -> train-reward -> bench-rl -> report on
    two simulated participants: the report shows, per recording, the simulator's trial count
    beside the loader's and its bad channels beside those found; its agreement of the labels
    with the true class equals a merge done here; every section is filled."""
    pytest.importorskip("highway_env")
    root, frames, model, bench = (tmp_path / n for n in ("dataset", "frames", "model", "bench"))
    steps = [
        ["simulate", "--out", root, "--subjects", "2", "--duration-s", "60", "--sessions",
         "braking", "--seed", "4", "-q"],
        ["preprocess", root, "-q"],
        ["erp", root, "--n-permutations", "1000", "--no-spatial", "-q"],
        ["labels", root, "-q"],
        ["export", root, "--out", frames, "-q"],
        ["train-reward", frames, "--out", model, "--folds", "2", "--epochs", "3",
         "--shuffled-control", "-q"],
        ["bench-rl", "--out", bench, "--preset", "demo", "--methods", "vanilla,ours",
         "--scenarios", "braking", "--reward-model", model, "--timesteps", "150", "-q"],
        ["report", root, "--model", model, "--bench-rl", bench, "--out", tmp_path / "r.html",
         "-q"],
    ]  # fmt: skip
    for args in steps:
        assert main([str(a) for a in args]) == 0, args
    shown = render(tmp_path / "r.html")
    check_page(shown)
    assert shown["notRun"] == []
    text = shown["text"]
    truth = pd.read_csv(root / "derivatives/simulation/recordings.tsv", sep="\t",
                        dtype={"subject": str})  # fmt: skip
    cleaning = {r["recording"]: r for r in shown["tables"]["cleaning"]}
    for row in truth.itertuples():
        key = RecordingKey(row.subject, row.task, row.acq, int(row.run))
        log_path = key.derivative_path(root, "cogpipe", suffix="log", extension=".json",
                                       description="clean")  # fmt: skip
        log = json.loads(log_path.read_text())
        shown_row = cleaning[key.label]
        assert shown_row["true bad channels (simulation)"] == row.bad_channels
        cell = shown_row["bad channels (criterion)"]
        found = [] if cell == "none" else [part.split(" ")[0] for part in cell.split("; ")]
        assert found == log["bad_channels"], shown_row
    recordings = shown["tables"]["recordings"]
    assert len(recordings) == len(Dataset(root)) == len(truth)
    for row in recordings:  # the loader's trial count and the simulator's
        assert row["trials"] == row["trials (simulation)"], row
    labels = pd.read_csv(root / "derivatives/erp/labels.tsv", sep="\t", dtype=str)
    sim = pd.read_csv(root / "derivatives/simulation/trials.tsv", sep="\t", dtype=str)
    keys = ["subject", "task", "acq", "run", "trial"]
    merged = labels[labels["label"].isin(["high", "low"])].merge(sim, on=keys)
    accuracy = (merged["label"] == merged["erp_class"]).mean()
    assert f"{100 * accuracy:.1f} % of {len(merged)} trials" in text
