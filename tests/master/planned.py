"""A study's planned runs as plain dicts, for tests that select runs by their fields."""
from __future__ import annotations

from typing import Any


def runs_of(study: Any) -> list[dict[str, Any]]:
    """Each planned run of ``study`` as {its spec's fields, run_id, sample, varied}, in design order."""
    return [{**p.spec.to_dict(), "run_id": p.run_id, "sample": p.sample, "varied": dict(p.varied)}
            for p in study.runs()]
