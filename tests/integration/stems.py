"""The documented file stem of a run's results, computed from the rule the README states (an independent oracle)."""
from __future__ import annotations

import hashlib
import json

DEFAULTS = {"controller": "pid_fontsm", "scenario": "sine", "stop_time": 20.0, "step": 0.001,
            "coupling": "gauss-seidel", "tde_delay_steps": 1, "divergence_limit": 100.0, "overrides": {}}


def stem(**changes) -> str:
    """<scenario>_<controller>, and the first 8 hex digits of the sha256 of the whole configuration (canonical
    JSON) when anything differs from the defaults."""
    config = {**DEFAULTS, **changes}
    base = f"{config['scenario']}_{config['controller']}"
    if config == DEFAULTS:
        return base
    return base + "_" + hashlib.sha256(json.dumps(config, sort_keys=True).encode()).hexdigest()[:8]
