"""Load the JSON Schemas of :mod:`cogdata.schemas` and check sidecars and tables against them.

JSON sidecars are validated with :mod:`jsonschema`. A TSV table is described by the schema of one
of its rows (``"x-kind": "tsv-row"``): ``required`` lists the required columns and each property
gives the column's type, unit, allowed values and range. Tables can have many rows (a frames
index has one row per frame), so they are checked column by column with pandas, against the same
keywords the row schema uses (``type``, ``enum``, ``minimum``, ``maximum``, ``pattern``).
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from pathlib import Path

import jsonschema
import numpy as np
import pandas as pd


@cache
def load_schema(name: str) -> dict:
    """Return the schema ``name`` (e.g. ``"events"``), checked against its meta-schema."""
    text = resources.files("cogdata.schemas").joinpath(f"{name}.schema.json").read_text()
    schema = json.loads(text)
    jsonschema.Draft202012Validator.check_schema(schema)
    return schema


def schema_names() -> list[str]:
    """Names of all shipped schemas."""
    files = resources.files("cogdata.schemas").iterdir()
    return sorted(f.name.removesuffix(".schema.json") for f in files if f.name.endswith(".json"))


def check_json(obj: object, name: str) -> list[str]:
    """Validate a JSON sidecar; return one message per problem (empty when valid)."""
    validator = jsonschema.Draft202012Validator(load_schema(name))
    problems = []
    for err in sorted(validator.iter_errors(obj), key=lambda e: list(e.absolute_path)):
        where = "/".join(str(p) for p in err.absolute_path) or "(top level)"
        problems.append(f"{where}: {err.message}")
    return problems


def _types(spec: dict) -> set[str]:
    t = spec.get("type", [])
    return {t} if isinstance(t, str) else set(t)


def check_table(df: pd.DataFrame, name: str) -> list[str]:
    """Check a table's columns against the row schema ``name``; one message per problem."""
    schema = load_schema(name)
    problems = []
    missing = [c for c in schema.get("required", []) if c not in df.columns]
    if missing:
        problems.append(f"missing required column(s) {', '.join(missing)}: add them")
    for col, spec in schema.get("properties", {}).items():
        if col not in df.columns:
            continue
        values = df[col]
        null = values.isna()
        types = _types(spec)
        if null.any() and "null" not in types and types:
            rows = np.flatnonzero(null.to_numpy())[:3].tolist()
            problems.append(f"column {col!r} has n/a values (rows {rows}) but must be filled")
        present = values[~null]
        if present.empty:
            continue
        if types & {"number", "integer"} and not types & {"string"}:
            numeric = pd.to_numeric(present, errors="coerce")
            if numeric.isna().any():
                bad = present[numeric.isna()].iloc[0]
                problems.append(f"column {col!r} must be numeric, found {bad!r}")
                continue
            if "integer" in types and "number" not in types:
                if not np.all(np.isclose(numeric, np.round(numeric))):
                    problems.append(f"column {col!r} must hold integers")
            if not np.all(np.isfinite(numeric)):
                problems.append(f"column {col!r} holds inf or NaN; write n/a for missing values")
            if "minimum" in spec and (numeric < spec["minimum"]).any():
                problems.append(
                    f"column {col!r} has values below {spec['minimum']} (min {numeric.min():g})"
                )
            if "maximum" in spec and (numeric > spec["maximum"]).any():
                problems.append(
                    f"column {col!r} has values above {spec['maximum']} (max {numeric.max():g})"
                )
        elif "boolean" in types:
            ok = present.map(lambda v: isinstance(v, bool | np.bool_) or v in (0, 1))
            if not ok.all():
                problems.append(f"column {col!r} must be true/false")
        if "enum" in spec:
            allowed = [v for v in spec["enum"] if v is not None]
            bad = ~present.astype(str).isin([str(v) for v in allowed])
            if bad.any():
                problems.append(
                    f"column {col!r} has value {present[bad].iloc[0]!r}; allowed: "
                    f"{', '.join(map(str, allowed))}"
                )
        if "pattern" in spec:
            bad = ~present.astype(str).str.fullmatch(spec["pattern"])
            if bad.any():
                problems.append(
                    f"column {col!r} value {present[bad].iloc[0]!r} does not match "
                    f"{spec['pattern']}"
                )
    return problems


def column_descriptions(name: str) -> dict[str, dict]:
    """BIDS-style column descriptions (``Description``, ``Units``, ``Levels``) from a row schema.

    Used to write the JSON sidecar that describes a TSV's columns.
    """
    out = {}
    for col, spec in load_schema(name).get("properties", {}).items():
        entry = {"Description": spec.get("description") or col}
        if spec.get("unit"):
            entry["Units"] = spec["unit"]
        if "enum" in spec:
            entry["Levels"] = {str(v): str(v) for v in spec["enum"] if v is not None}
        out[col] = entry
    return out


def assert_valid_json(obj: object, name: str, path: str | Path) -> None:
    """Raise :class:`~cogdata.errors.DatasetError` naming ``path`` if ``obj`` is invalid."""
    from .errors import DatasetError

    problems = check_json(obj, name)
    if problems:
        raise DatasetError(path, f"does not match schema {name}: {problems[0]}")
