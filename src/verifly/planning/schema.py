"""The JSON Schema of `verifly plan --json`, `verifly check --json` and summary.json.

The schema is a file shipped with the package (`verifly/data/plan.schema.json`), so
other tools can read it; `validate` checks a document against one of its parts.
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources
from typing import Literal

import jsonschema

Part = Literal["plan", "check", "summary"]


@cache
def schema() -> dict[str, object]:
    """The whole schema (its parts under `$defs`)."""
    text = resources.files("verifly").joinpath("data/plan.schema.json").read_text("utf-8")
    out: dict[str, object] = json.loads(text)
    return out


def validate(document: object, part: Part) -> None:
    """Raise `jsonschema.ValidationError` (naming the key) unless `document` fits `part`."""
    whole = schema()
    jsonschema.Draft202012Validator.check_schema(whole)
    jsonschema.validate(
        document,
        {"$schema": whole["$schema"], "$defs": whole["$defs"], "$ref": f"#/$defs/{part}"},
        cls=jsonschema.Draft202012Validator,
    )
