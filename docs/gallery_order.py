"""The order of the examples in the gallery: the study's chain, then the benchmark."""

from __future__ import annotations

ORDER = (
    "plot_load_and_erp.py",
    "clean_recording.py",
    "plot_label_and_export.py",
    "plot_reward_model.py",
    "plot_braking_env.py",
    "read_bench_rl.py",
)


class StudyOrder:
    """sphinx-gallery's ``within_subsection_order``: examples in :data:`ORDER`, others last."""

    def __init__(self, src_dir: str) -> None:
        self.src_dir = src_dir

    def __call__(self, filename: str) -> tuple[int, str]:
        rank = ORDER.index(filename) if filename in ORDER else len(ORDER)
        return rank, filename

    def __repr__(self) -> str:
        return "StudyOrder"
