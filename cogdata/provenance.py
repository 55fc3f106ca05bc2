"""Provenance records written beside every output (inputs with checksums, parameters,
package versions, seed, duration)."""

from __future__ import annotations

import platform
import sys
from importlib import metadata
from pathlib import Path

from . import io

_PACKAGES = (
    "cognitive-reward", "numpy", "scipy", "pandas", "pyarrow", "mne", "mne-bids", "pybv",
    "mne-icalabel", "pyprep", "meegkit", "python-picard", "torch", "torchvision",
    "gymnasium", "highway-env", "stable-baselines3",
)  # fmt: skip


def package_versions(packages: tuple[str, ...] = _PACKAGES) -> dict[str, str]:
    """Installed versions of the packages the toolkit uses (absent ones are left out)."""
    out = {"python": platform.python_version()}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def provenance(
    *,
    tool: str,
    inputs: list[str | Path],
    parameters: dict,
    seed: int | None,
    root: str | Path | None = None,
    duration_s: float | None = None,
) -> dict:
    """Build a provenance record (see ``schemas/provenance.schema.json``)."""
    root = Path(root) if root is not None else None
    entries = []
    for path in inputs:
        path = Path(path)
        rel = path.relative_to(root) if root is not None and path.is_relative_to(root) else path
        entries.append({"path": str(rel), "sha256": io.sha256sum(path)})
    record = {
        "tool": tool,
        "tool_version": package_versions().get("cognitive-reward", "unknown"),
        "command": " ".join(sys.argv),
        "inputs": entries,
        "parameters": parameters,
        "versions": package_versions(),
        "seed": seed,
    }
    if duration_s is not None:
        record["duration_s"] = round(float(duration_s), 3)
    return record
