"""The thesis verdicts: each rule at and around its named thresholds."""

from __future__ import annotations

import pytest

from lib import verdicts as vd


def test_verdict_rejects_unknown_labels() -> None:
    with pytest.raises(ValueError, match="unknown verdict"):
        vd.Verdict("maybe", "x")
    assert vd.Verdict(vd.REPRODUCED, "e").to_dict() == {"verdict": "reproduced", "evidence": "e"}


# --------------------------------------------------------------------------- stage 03: feature importance


# --------------------------------------------------------------------------- stage 04: mechanical


# --------------------------------------------------------------------------- stage 05: specific


# --------------------------------------------------------------------------- stage 06: transfer


# --------------------------------------------------------------------------- stage 07: classifiers
