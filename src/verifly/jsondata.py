"""The one name for the JSON-shaped records verifly reads by key.

An event (a line of events.jsonl, the `on_event` payload), a summary.json, a sweep's
result row: objects whose keys depend on their kind, that come from a parser (or go to
one) and whose readers know the keys they ask for. `JsonObject` is that record, spelled
once: everything else verifly passes around has a type mypy checks.
"""

from __future__ import annotations

from typing import Any

JsonObject = dict[str, Any]
"""A parsed (or about to be written) JSON object: keys known to its reader, not to mypy."""
