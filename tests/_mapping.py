"""The signal mapping as the pipeline has it: params.yaml's ``decode.signals``, its one home."""

from __future__ import annotations

import copy
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def params_signal_mapping() -> dict[str, dict[str, str]]:
    """A fresh copy of the default profile's ``decode.signals`` (tests may edit it)."""
    with (ROOT / "params.yaml").open() as handle:
        return copy.deepcopy(yaml.safe_load(handle)["decode"]["signals"])
