"""Sections 5 and 6 of the study report: the reward model's cross-validation (``MODEL/``, as
``cogreward train-reward`` writes it) and the driving benchmark (``BENCH/``, as ``cogreward
bench-rl`` writes it)."""

from __future__ import annotations

from pathlib import Path

from cogdata.errors import DatasetError

from . import markup
from .context import PARTIAL, Context, Section


def _ceilings(ctx: Context, model: Path, cv) -> list[dict]:
    """The two ceilings of a frame classifier of the true class (:mod:`cogdata.ceilings`),
    from the export the model was trained on (``model.json`` names it); the Bayes ceiling of
    each fold (``cv.csv``) when the export is not at hand."""
    rows = []
    meta_path = model / "model.json"
    simulation = {}
    if meta_path.is_file():
        meta = ctx.inputs.json(meta_path, command=f"cogreward train-reward EXPORT --out {model}")
        export = (meta.get("training_data") or {}).get("export")
        export_json = Path(export) / "export.json" if export else None
        if export_json is not None and export_json.is_file():
            export_meta = ctx.inputs.json(
                export_json, command=f"cogreward export ROOT --out {export}"
            )
            simulation = export_meta.get("simulation") or {}
    names = {"bayes_ceiling": "Bayes (knows each trial's p_high)",
             "footprint_ceiling": "footprint (sees only the vehicles' pixels)"}  # fmt: skip
    for key, name in names.items():
        if simulation.get(key) is not None:
            rows.append({"ceiling": name, "accuracy vs true class (%)":
                         markup.number(100 * float(simulation[key]), "{:.1f}"),
                         "definition": simulation.get(f"{key}_definition", "")})  # fmt: skip
    if not rows and cv is not None and "bayes_ceiling" in cv and cv["bayes_ceiling"].notna().any():
        rows.append({"ceiling": "Bayes, mean of the folds (cv.csv)",
                     "accuracy vs true class (%)":
                     markup.number(100 * float(cv["bayes_ceiling"].mean()), "{:.1f}"),
                     "definition": "mean(max(p_high, 1 - p_high)) over each fold's test "
                     "stacks"})  # fmt: skip
    return rows


def model_section(ctx: Context) -> Section:
    """The cross-validation table (summary.md with its caption), the shuffled-label control,
    the ceilings on simulated data and the final model."""
    section = Section("model", "5. Reward model")
    model = ctx.model
    section.inputs = ["MODEL/summary.md", "MODEL/summary.csv", "MODEL/cv.csv", "MODEL/model.json"]
    if model is None:
        section.not_run(
            "No reward model given (--model MODEL).",
            [ctx.command("export", ctx.root, "--out", "FRAMES"),
             ctx.command("train-reward", "FRAMES", "--out", "MODEL", "--models",
                         "light,resnet18", "--shuffled-control"),
             ctx.command("report", ctx.root, "--model", "MODEL", "--out", ctx.out)],
        )  # fmt: skip
        return section
    command = ctx.command("train-reward", "EXPORT", "--out", model, "--overwrite")
    summary_csv, summary_md = model / "summary.csv", model / "summary.md"
    if not summary_csv.is_file():
        raise DatasetError(
            model, "has no summary.csv: not a `cogreward train-reward` output; pass the model "
            "folder to --model",
        )  # fmt: skip
    summary = ctx.inputs.table(summary_csv, command=command, required=("model", "label", "mean"))
    cv = None
    if (model / "cv.csv").is_file():
        cv = ctx.inputs.table(model / "cv.csv", command=command, required=("model", "fold"))
    if summary_md.is_file():
        body = markup.markdown_tables(ctx.inputs.text(summary_md, command=command),
                                      data_table="model-summary")  # fmt: skip
    else:
        body = markup.table(summary, data_table="model-summary-0")
    section.html("Cross-validation (Table 1)", body)
    section.finding = "; ".join(
        f"{r['label']} {r['mean']:.1f} +- {r['std']:.1f} %" for _, r in summary.iterrows()
    )
    control = summary[summary["model"].astype(str).str.endswith("_shuffled")]
    if len(control):
        rows = [{"model": r["label"], "accuracy (%)": f"{r['mean']:.1f} +- {r['std']:.1f}",
                 "AUC": markup.number(r.get("auc"), "{:.3f}"), "chance": "50 %"}
                for _, r in control.iterrows()]  # fmt: skip
        body = markup.table(rows, data_table="model-control") + markup.paragraph(
            "Labels shuffled within subject, the same folds: a model that learns the labels "
            "from the frames scores above it; near 50 % it shows that nothing leaks into the "
            "folds."
        )
    else:
        section.status = PARTIAL
        section.note = "no shuffled-label control"
        body = markup.not_run(
            "The shuffled-label control was not run.",
            [ctx.command("train-reward", "EXPORT", "--out", model, "--shuffled-control",
                         "--overwrite")], step="model-control",
        )  # fmt: skip
    section.html("Control", body, tags=("control",) if len(control) else ("not-run",))
    ceilings = _ceilings(ctx, model, cv)
    if ceilings:
        section.finding += "; ceilings " + ", ".join(
            f"{c['ceiling'].split(' ')[0]} {c['accuracy vs true class (%)']} %" for c in ceilings
        )
        section.html("Ceilings on simulated data", markup.table(
            ceilings, data_table="model-ceilings",
        ) + markup.paragraph(
            "Upper bounds on the accuracy against the true ERP class of any classifier that "
            "sees only frames (cogdata.ceilings); compare the 'Vs true class' column."
        ), tags=("truth",))  # fmt: skip
    meta_path = model / "model.json"
    if meta_path.is_file():
        meta = ctx.inputs.json(meta_path, command=command)
        training = meta.get("training") or {}
        weights = meta.get("weights") or {}
        section.html("Final model", markup.facts([
            ("model", meta.get("model")), ("output", meta.get("output")),
            ("input", f"{meta.get('input', {}).get('shape')} {meta.get('input', {}).get('dtype')}"),
            ("epochs", f"{training.get('epochs')} ({training.get('epochs_rule', '')})"),
            ("stacks", training.get("n_stacks")),
            ("weights", f"{weights.get('file')} sha256 {weights.get('sha256')}"),
        ]))  # fmt: skip
    section.html("Provenance: reward model",
                 ctx.provenance([model / "provenance.json"], command=command, shown_as="model"),
                 tags=("provenance",))  # fmt: skip
    return section


def _training_episodes(bench: Path) -> int | None:
    """Training episodes that ended, over the runs' ``curve.csv`` (None without runs)."""
    curves = sorted((bench / "runs").glob("*/curve.csv"))
    if not curves:
        return None
    total = 0
    for path in curves:
        with open(path, encoding="utf-8", errors="replace") as f:
            total += max(sum(1 for line in f if line.strip()) - 1, 0)
    return total


def bench_section(ctx: Context) -> Section:
    """Table 2 with the reference drivers and the bootstrap CIs, the probability of
    improvement, the training curves and the attention maps."""
    section = Section("bench", "6. Driving benchmark")
    bench = ctx.bench
    section.inputs = ["BENCH/table2.md|csv", "BENCH/references.*", "BENCH/improvement.*",
                      "BENCH/curves.png", "BENCH/attention.png"]  # fmt: skip
    if bench is None:
        section.not_run(
            "No benchmark given (--bench-rl BENCH).",
            [ctx.command("bench-rl", "--out", "BENCH", "--reward-model", "MODEL", "--dataset",
                         ctx.root),
             ctx.command("report", ctx.root, "--bench-rl", "BENCH", "--out", ctx.out)],
        )  # fmt: skip
        return section
    command = ctx.command("bench-rl", "--out", bench)
    if not (bench / "table2.csv").is_file():
        raise DatasetError(
            bench, "has no table2.csv: not a finished `cogreward bench-rl` output; pass its "
            "--out folder to --bench-rl (or finish it: rerun bench-rl, it resumes)",
        )  # fmt: skip
    table2 = ctx.inputs.table(bench / "table2.csv", command=command,
                              required=("track", "scenario", "method"))  # fmt: skip
    if (bench / "table2.md").is_file():
        body = markup.markdown_tables(ctx.inputs.text(bench / "table2.md", command=command),
                                      data_table="table2")  # fmt: skip
    else:
        body = markup.table(table2, data_table="table2-0")
        if (bench / "references.csv").is_file():
            body += markup.table(ctx.inputs.table(bench / "references.csv", command=command),
                                 data_table="table2-1")  # fmt: skip
    section.html("Table 2 and the reference drivers", body)
    if "DS_iqm" in table2 and len(table2):
        best = table2.loc[table2.groupby(["track", "scenario"])["DS_iqm"].idxmax()]
        section.finding = f"{len(table2)} rows of Table 2; highest DS IQM: " + "; ".join(
            f"{r['track']} {r['scenario']}: {r['method']} {r['DS_iqm']:.1f} "
            f"[{r['DS_iqm_lo']:.1f}, {r['DS_iqm_hi']:.1f}]"
            for _, r in best.iterrows()
        )
    if (bench / "improvement.md").is_file():
        body = markup.markdown_tables(ctx.inputs.text(bench / "improvement.md", command=command),
                                      data_table="improvement")  # fmt: skip
    elif (bench / "improvement.csv").is_file():
        body = markup.table(ctx.inputs.table(bench / "improvement.csv", command=command),
                            data_table="improvement-0")  # fmt: skip
    else:
        body = markup.paragraph("No improvement table (a single method).")
    section.html("Probability of improvement", body)
    captions = {
        "curves.png": "Training curves: episode return and rolling collision rate over "
        "training steps, per method and seed.",
        "attention.png": "Attention maps of the image policy over the frames it saw.",
    }
    episodes = _training_episodes(bench)
    if episodes == 0:
        captions["curves.png"] += (
            " Empty: no training episode ended within the runs' steps (a longer preset, "
            "e.g. --preset smoke, draws them)."
        )
    for name, caption in captions.items():
        if (bench / name).is_file():
            section.image(f"Figure: {name}", ctx.inputs.image(bench / name, command=command),
                          caption=caption)  # fmt: skip
        else:
            section.html(f"Figure: {name}", markup.paragraph(
                f"No {name} in {bench} (the state track draws no attention map)."))  # fmt: skip
    prov_path = bench / "provenance.json"
    if prov_path.is_file():
        prov = ctx.inputs.json(prov_path, command=command)
        if (prov.get("parameters") or {}).get("complete") is False:
            section.status = PARTIAL
            section.note = "benchmark not complete"
    section.html("Provenance: driving benchmark",
                 ctx.provenance([prov_path], command=command, shown_as="bench"),
                 tags=("provenance",))  # fmt: skip
    return section
