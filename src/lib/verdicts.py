"""The thesis's findings judged on this study's numbers: one function per finding.

Each function takes the computed results of one stage and returns a ``Verdict``: one of
``REPRODUCED``, ``PARTLY`` or ``NOT_REPRODUCED`` (the labels ``lib.report`` reads) plus the evidence sentence the report prints. Every threshold a
verdict uses is a named, documented module constant, so a reader sees what "reproduced"
means without opening a notebook, and the tests pin each rule at its boundaries.
"""

from __future__ import annotations

from dataclasses import dataclass

REPRODUCED = "reproduced"
PARTLY = "partly reproduced"
NOT_REPRODUCED = "not reproduced"


@dataclass(frozen=True)
class Verdict:
    """A judged thesis finding: the verdict and the numbers behind it."""

    verdict: str
    evidence: str

    def __post_init__(self) -> None:
        if self.verdict not in (REPRODUCED, PARTLY, NOT_REPRODUCED):
            raise ValueError(f"unknown verdict {self.verdict!r}")

    def to_dict(self) -> dict[str, str]:
        """The ``findings`` entry of a stage's metrics."""
        return {"verdict": self.verdict, "evidence": self.evidence}


# --------------------------------------------------------------------------- stage 03: feature importance


# --------------------------------------------------------------------------- stage 04: mechanical


# --------------------------------------------------------------------------- stage 05: specific


# --------------------------------------------------------------------------- stage 06: transfer


# --------------------------------------------------------------------------- stage 07: classifiers
