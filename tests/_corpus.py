"""The bad-input corpus registry: which test exercises which bad-frame kind or table defect."""

from __future__ import annotations

from collections.abc import Callable

COVERED: dict[str, list[str]] = {}


def covers(*kinds: str) -> Callable:
    """Register the kinds a corpus case asserts an exact outcome for."""

    def mark(test: Callable) -> Callable:
        for kind in kinds:
            COVERED.setdefault(kind, []).append(test.__name__)
        return test

    return mark


def coverage_table() -> list[str]:
    """One line per covered kind: the cases that exercise it (the terminal summary)."""
    return [f"{kind:>24}: {', '.join(sorted(set(t)))}" for kind, t in sorted(COVERED.items())]
