"""``cogreward train-reward``: cross-validate the reward models and train the final one.

Registered in :mod:`cogreward.cli` through :func:`add_parser` and :func:`run`. Writes, into
``--out`` (atomically: the folder appears complete or not at all)::

    cv.csv           one row per model and fold: accuracy, balanced accuracy, AUC, F1, n, ...,
                     accuracy_true / auc_true against the simulator's true class, bayes_ceiling
    summary.csv      the study's Table 1: accuracy per fold F1..F5, mean, std, FPS at batch 1
    summary.md       the same as Markdown, with its caption
    history.csv      losses per model, fold and epoch
    predictions.parquet  out-of-fold probability of every stack per model and fold: trial id,
                     subject, fold, model, probability, label; true class and p_high when the
                     export is of simulated data (-1 / n/a otherwise)
    folds.json       test and validation subjects of each fold
    model.safetensors, model.json, model.onnx   the final model (see rewardmodel.checkpoint)
    provenance.json  inputs with checksums, parameters, versions, seed, duration
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from cogdata.safety import bounded

logger = logging.getLogger("rewardmodel")
TOOL = "cogreward train-reward"


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``train-reward`` subcommand to ``subparsers``."""
    p = subparsers.add_parser(
        "train-reward",
        help="cross-validate the reward models on a labelled export and train the final one",
        description="Subject-grouped k-fold cross-validation (stratified by label, seeded, "
        "early stopping on held-out training subjects, class-weighted BCE) of the light CNN "
        "and the torchvision baselines on the same folds; writes cv.csv, the summary table "
        "(CSV + Markdown) and the final model (safetensors + metadata + ONNX) trained on all "
        "subjects.",
    )
    p.add_argument("export_dir", type=Path, help="a labelled frame export (cogreward export)")
    p.add_argument("--out", required=True, type=Path, help="model folder to create")
    p.add_argument("--folds", type=bounded(int, 2, 20), default=5,
                   help="cross-validation folds, 2-20 (default 5)")  # fmt: skip
    p.add_argument(
        "--models", default="light",
        help="comma-separated: light,resnet18,swin_t,convnext_t (default light)",
    )  # fmt: skip
    p.add_argument("--epochs", default="60",
                   help="max epochs per fold, 1-10000 (default 60); per model as "
                   "'60,resnet18=12' or 'light=60,resnet18=12' (a bare number: every other "
                   "model)")  # fmt: skip
    p.add_argument("--patience", type=bounded(int, 1, 10000), default=20,
                   help="early-stopping patience in epochs, 1-10000 (default 20)")  # fmt: skip
    p.add_argument("--batch-size", type=bounded(int, 2, 4096), default=32,
                   help="stacks per step, 2-4096 (default 32)")  # fmt: skip
    p.add_argument("--lr", type=bounded(float, 0, 1, lo_open=True), default=None,
                   help="AdamW learning rate, (0, 1] (default: per model, light 3e-3, resnet18 "
                   "1e-3, swin_t/convnext_t 3e-4)")  # fmt: skip
    p.add_argument("--seed", type=bounded(int, 0, 2**32 - 1), default=0,
                   help="random seed, 0-4294967295 (default 0)")  # fmt: skip
    p.add_argument(
        "--shuffled-control", action="store_true",
        help="also cross-validate the light model on labels shuffled within subject "
        "(chance-level control, same folds)",
    )  # fmt: skip
    p.add_argument(
        "--final-model", default="light",
        help="model trained on all subjects and exported (default light; 'none' to skip)",
    )  # fmt: skip
    p.add_argument("--no-onnx", action="store_true", help="do not write model.onnx")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous model folder of `cogreward train-reward` at --out "
                   "(recognised by its provenance.json); nothing else is replaced")  # fmt: skip
    p.add_argument("--n-jobs", type=bounded(int, 1, 256), default=1,
                   help="folds trained at once, each in its own process on one thread, 1-256 "
                   "(default 1); the results do not depend on it")  # fmt: skip
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``train-reward``; bad input raises (the CLI prints one line and exits 2)."""
    from .checkpoint import OnnxParityError

    try:
        return _train_reward(args)
    except OnnxParityError as exc:  # the ONNX check failed: nothing was written
        print(f"error: {exc}", file=sys.stderr)
        return 1


def _train_reward(args: argparse.Namespace) -> int:
    import numpy as np
    import pandas as pd

    from cogdata import io as cio
    from cogdata.export import FRAMES, MANIFEST, FrameExport
    from cogdata.export import META as EXPORT_META
    from cogdata.provenance import provenance
    from cogdata.safety import check_output, check_replace, check_writable, safe_output

    from . import checkpoint, train
    from .models import build_model, parse_models
    from .speed import frames_per_second

    started = time.perf_counter()
    models = parse_models(args.models)
    final = None if args.final_model in ("none", "") else parse_models(args.final_model)[0]
    if args.folds < 2:
        raise ValueError(f"--folds must be >= 2, got {args.folds}")
    max_epochs, model_epochs = train.parse_epochs(args.epochs)
    config = train.TrainConfig(
        max_epochs=max_epochs, model_epochs=model_epochs, patience=args.patience,
        batch_size=args.batch_size, lr=args.lr, seed=args.seed,
    )  # fmt: skip
    progress = not args.quiet
    export = FrameExport(args.export_dir, verify=True)
    inputs = [args.export_dir]
    check_output(args.out, inputs)  # before any work: never write over the training data
    check_writable(args.out)
    check_replace(args.out, tool=TOOL, overwrite=args.overwrite)
    data = train.load_labelled(export, n_folds=args.folds)
    with safe_output(args.out, tool=TOOL, inputs=inputs, overwrite=args.overwrite) as tmp:
        cv = train.cross_validate(data, models, n_folds=args.folds, config=config,
                                  progress=progress, n_jobs=args.n_jobs)  # fmt: skip
        tables = [cv.table]
        histories = [cv.history.assign(shuffled=False)]
        predictions = [cv.predictions.assign(shuffled=False)]
        if args.shuffled_control:
            control = train.cross_validate(data, ["light"], n_folds=args.folds, config=config,
                                           shuffle_labels=True, progress=progress,
                                           n_jobs=args.n_jobs)  # fmt: skip
            tables.append(control.table)
            histories.append(control.history.assign(shuffled=True))
            predictions.append(control.predictions.assign(shuffled=True))
        manifest = export.labelled()
        predictions = train.with_manifest(pd.concat(predictions, ignore_index=True), manifest)
        table = train.truth_metrics(pd.concat(tables, ignore_index=True), predictions)
        fps = {}
        with train.deterministic(1):
            for name in models:
                model = build_model(name, data.n_frames)
                fps[name] = max(  # best of three: another process can slow one window down
                    frames_per_second(model, batch_size=1, n_frames=data.n_frames,
                                      frame_shape=data.frame_shape, min_time_s=0.3)
                    for _ in range(3)
                )  # fmt: skip
        summary = train.summary_table(cv, fps, table[~table["shuffled"].astype(bool)])
        if args.shuffled_control:
            shuffled = train.summary_table(control, {"light": fps.get("light", np.nan)},
                                           table[table["shuffled"].astype(bool)])  # fmt: skip
            shuffled["model"] = "light_shuffled"
            shuffled["label"] = "Light CNN, shuffled labels (control)"
            summary = pd.concat([summary, shuffled], ignore_index=True)
        table.to_csv(tmp / "cv.csv", index=False, float_format="%.4f")
        summary.to_csv(tmp / "summary.csv", index=False)
        note = f"{len(data.labels)} labelled stacks of {len(np.unique(data.subjects))} subjects."
        simulation = export.meta.get("simulation") or {}
        markdown = train.summary_markdown(
            summary, note=note, bayes_ceiling=simulation.get("bayes_ceiling"),
            footprint_ceiling=simulation.get("footprint_ceiling"),
        )  # fmt: skip
        (tmp / "summary.md").write_text(markdown, encoding="utf-8")
        pd.concat(histories, ignore_index=True).to_csv(tmp / "history.csv", index=False,
                                                        float_format="%.5f")  # fmt: skip
        predictions.to_parquet(tmp / "predictions.parquet", index=False)
        folds = [{"fold": f.number, "test_subjects": f.test_subjects,
                  "val_subjects": sorted(np.unique(data.subjects[f.val]).tolist()),
                  "n_train": len(f.train), "n_val": len(f.val), "n_test": len(f.test)}
                 for f in cv.folds]  # fmt: skip
        cio.write_json(tmp / "folds.json", {"seed": args.seed, "folds": folds})
        outputs = ["cv.csv", "summary.csv", "summary.md", "history.csv", "predictions.parquet",
                   "folds.json"]  # fmt: skip
        if final is not None:
            if final in models:
                epochs = int(np.median(cv.best_epochs(final)))
            else:
                epochs = config.epochs_for(final)
            result = train.train_final(data, final, config, epochs=max(epochs, 1),
                                       progress=progress)  # fmt: skip
            rows = cv.table[cv.table["model"] == final]
            training = {
                "config": train.config_dict(config), "epochs": max(epochs, 1),
                "epochs_rule": "median best epoch of the CV folds",
                "n_stacks": int(len(data.labels)),
                "cv_accuracy_mean": float(rows["accuracy"].mean()) if len(rows) else None,
                "cv_folds": int(args.folds),
            }  # fmt: skip
            meta = checkpoint.build_metadata(
                final, n_frames=data.n_frames, frame_shape=data.frame_shape,
                export_meta=export.meta, export_path=export.path.absolute(), training=training,
            )  # fmt: skip
            checkpoint.save_model(
                result.model, meta, tmp, onnx=not args.no_onnx, check_frames=data.frames[:64]
            )
            outputs += [checkpoint.WEIGHTS, checkpoint.META]
            outputs += [] if args.no_onnx else [checkpoint.ONNX]
        record = provenance(
            tool=TOOL,
            inputs=[export.path / n for n in (EXPORT_META, MANIFEST, FRAMES)],
            parameters={
                "models": models,
                "folds": args.folds,
                "final_model": final,
                "shuffled_control": args.shuffled_control,
                "onnx": not args.no_onnx,
                **train.config_dict(config),
            },  # fmt: skip
            seed=args.seed,
            duration_s=time.perf_counter() - started,
        )
        record["outputs"] = outputs
        cio.write_json(tmp / "provenance.json", record)
    print(markdown)
    out = Path(args.out)
    print(f"cross-validation: {out / 'cv.csv'}; table: {out / 'summary.md'}")
    if final is not None:
        print(f"final model ({final}): {out / checkpoint.WEIGHTS}, {out / checkpoint.META}"
              + ("" if args.no_onnx else f", {out / checkpoint.ONNX}"))  # fmt: skip
    logger.info("train-reward took %.1f s", time.perf_counter() - started)
    return 0
