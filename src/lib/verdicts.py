"""The thesis's findings judged on this study's numbers: one function per finding.

Each function takes the computed results of one stage and returns a ``Verdict``: one of
``REPRODUCED``, ``PARTLY`` or ``NOT_REPRODUCED`` (the labels ``lib.report`` reads) plus the
evidence sentence the report prints. Every threshold a verdict uses is a named, documented
module constant, so a reader sees what "reproduced" means without opening a notebook, and the
tests pin each rule at its boundaries.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import pandas as pd

from lib import thesis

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


# ------------------------------------------------------------------------ stage 02: autocorrelation

# Figure 3.5 is reproduced when the dominant ACF peak of boom acceleration lies within ±20 % of
# the thesis's lag (50 samples at 40 Hz: 40..60 counts). Stage 02's prose only, no metrics entry.
PEAK_LAG_TOLERANCE = 0.2


def boom_period_reproduced(
    peak_lag: int, thesis_lag: int = thesis.THESIS_AUTOCORR_PEAK_LAG_SAMPLES
) -> Verdict:
    """Does the boom ring at the thesis's period? ``peak_lag`` 0 means no dominant peak."""
    close = abs(peak_lag - thesis_lag) <= PEAK_LAG_TOLERANCE * thesis_lag
    return Verdict(
        REPRODUCED if close else NOT_REPRODUCED,
        f"dominant peak at lag {peak_lag} (thesis {thesis_lag}, ±{100 * PEAK_LAG_TOLERANCE:.0f} %)",
    )


# --------------------------------------------------------------------- stage 03: feature importance

# Positive pressure's r matches the thesis's (0.6) when closer than this (strictly); being the
# most correlated feature at all is "partly reproduced".
CORRELATION_TOLERANCE = 0.1
# "Barely changes the MAE": shuffling the feature raises the test MAE by less than this
# percentage of the unshuffled baseline (strictly) ...
DISPENSABLE_MAX_INCREASE_PCT = 1.0
# ... and the effect is "stable" when its mean exceeds its seed-to-seed spread (the std between
# networks, or within one network's permutations when only one was trained): no free constant.


def most_correlated(correlation: Mapping[str, float]) -> tuple[str, float]:
    """The feature (thesis key) with the largest |r| with payload mass, payload itself left out;
    the first in ``correlation``'s order on a tie; undefined (NaN) correlations are skipped."""
    r = {k: float(v) for k, v in correlation.items() if k != "payload_mass" and pd.notna(v)}
    if not r:
        raise ValueError("no feature correlation given")
    top = max(r, key=lambda k: abs(r[k]))
    return top, r[top]


def positive_pressure_most_correlated(correlation: Mapping[str, float]) -> Verdict:
    """Table 3.1: positive pressure has the largest |r| with payload (reproduced if its r is
    within ``CORRELATION_TOLERANCE`` of the thesis's, partly if not)."""
    top, r_top = most_correlated(correlation)
    r_thesis = thesis.THESIS_TABLE_3_1["positive_pressure"]
    if top != "positive_pressure":
        verdict = NOT_REPRODUCED
    elif abs(r_top - r_thesis) < CORRELATION_TOLERANCE:
        verdict = REPRODUCED
    else:
        verdict = PARTLY
    label = thesis.THESIS_FEATURE_NAMES[top]
    return Verdict(verdict, f"most correlated: {label}, r = {r_top:.3f} (thesis {r_thesis})")


def negligible_shuffling(summary: pd.DataFrame) -> pd.DataFrame:
    """Per feature of a shuffling summary (columns ``increase_kg``, ``increase_pct``,
    ``between_models_std``, ``within_std``): ``dispensable`` (below
    ``DISPENSABLE_MAX_INCREASE_PCT``) and ``stable`` (effect larger than its spread)."""
    spread = summary.between_models_std.fillna(summary.within_std)
    return pd.DataFrame(
        {
            "dispensable": summary.increase_pct < DISPENSABLE_MAX_INCREASE_PCT,
            "stable": spread < summary.increase_kg.abs(),
        },
        index=summary.index,
    )


def linear_and_pitch_acceleration_unimportant(
    summary: pd.DataFrame, features: Sequence[str]
) -> Verdict:
    """Figure 3.6: each of the thesis's unimportant features among ``features`` (SI names, in
    that order) is dispensable and stable (``negligible_shuffling``): all of them reproduced,
    some partly, none not."""
    named = [f for f in features if thesis.thesis_key(f) in thesis.THESIS_UNIMPORTANT_FEATURES]
    if not named:
        raise ValueError(f"none of {thesis.THESIS_UNIMPORTANT_FEATURES} is among {features}")
    flags = negligible_shuffling(summary)
    agree = [f for f in named if flags.dispensable[f] and flags.stable[f]]
    if len(agree) == len(named):
        verdict = REPRODUCED
    elif agree:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    effects = ", ".join(
        f"{thesis.feature_label(f)} {summary.loc[f, 'increase_kg']:+.0f} kg "
        f"({summary.loc[f, 'increase_pct']:.1f} % of baseline)"
        for f in named
    )
    return Verdict(verdict, "shuffling increase " + effects)


# --------------------------------------------------------------------------- stage 04: mechanical

# The thesis's accuracy target: MAPE_max below 1 %. A model above it (strictly) is unreliable.
TARGET_MAPE_MAX_PCT = 1.0
# "Its errors centre on zero": the median error lies within ±1 % of full scale (strictly).
CENTRED_MEDIAN_FRACTION_FS = 0.01


def mechanical_alone_unreliable(
    regression: Mapping[str, float], median_error_kg: float, full_scale_kg: float
) -> Verdict:
    """Table 4.1: the mechanical model misses the MAPE_max target (partly reproduced) and its
    median error is centred on zero (reproduced); meeting the target is not reproduced.
    ``regression`` holds ``lib.metrics.regression_metrics`` of the test windows."""
    centred = abs(median_error_kg) < CENTRED_MEDIAN_FRACTION_FS * full_scale_kg
    misses = regression["mape_max_pct"] > TARGET_MAPE_MAX_PCT
    if misses and centred:
        verdict = REPRODUCED
    elif misses:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    evidence = (
        f"MAPE_max {regression['mape_max_pct']:.2f} % (target < {TARGET_MAPE_MAX_PCT:g} %), "
        f"1%RER {regression['rer1_pct']:.2f} %, median error {median_error_kg:+.0f} kg "
        f"({'within' if centred else 'outside'} ±{100 * CENTRED_MEDIAN_FRACTION_FS:g} % FS)"
    )
    return Verdict(verdict, evidence)


# --------------------------------------------------------------------------- stage 05: specific

# The specific model misses the thesis's target (``TARGET_MAPE_MAX_PCT``) when its MAPE_max is
# at or above it (the thesis's "does not meet the < 1 % target").

# The mechanical feature helps (or hurts) when the mean test MAE over seeds moves by more than
# this many seed spreads (strictly); the spread is the larger population std over the seeds of
# the two trainings, with and without the feature.
MECHANICAL_EFFECT_SEED_SPREADS = 1.0


def specific_misses_1pct_target(mape_max_pct: float) -> Verdict:
    """Table 4.2 / 5.2: the specific model misses the MAPE_max target (reproduced if it does)."""
    misses = mape_max_pct >= TARGET_MAPE_MAX_PCT
    return Verdict(
        REPRODUCED if misses else NOT_REPRODUCED,
        f"MAPE_max {mape_max_pct:.2f} % (thesis {thesis.THESIS_TABLE_4_2['mape_max_pct']} %, "
        f"target < {TARGET_MAPE_MAX_PCT:g} %)",
    )


def specific_beats_mechanical(
    specific: Mapping[str, float], mechanical: Mapping[str, float]
) -> Verdict:
    """4.2 / 5.2: on the same test windows the specific model has both the lower MAE and the
    higher 1%RER (strictly) than the mechanical estimate; ``regression_metrics`` of each."""
    better = (
        specific["mae_kg"] < mechanical["mae_kg"] and specific["rer1_pct"] > mechanical["rer1_pct"]
    )
    return Verdict(
        REPRODUCED if better else NOT_REPRODUCED,
        f"same test windows: MAE {specific['mae_kg']:.0f} vs {mechanical['mae_kg']:.0f} kg, "
        f"1%RER {specific['rer1_pct']:.1f} vs {mechanical['rer1_pct']:.1f} %",
    )


def mechanical_helps_as_feature(
    with_mae_kg: Sequence[float], without_mae_kg: Sequence[float]
) -> Verdict:
    """5.1: the test MAE per training seed with and without the mechanical feature (same seeds,
    architecture and windows); it helps when the mean without it is higher by more than
    ``MECHANICAL_EFFECT_SEED_SPREADS`` seed spreads. Hurting is said in the evidence."""
    with_s = pd.Series(list(with_mae_kg), dtype=float)
    without_s = pd.Series(list(without_mae_kg), dtype=float)
    with_mae, without_mae = float(with_s.mean()), float(without_s.mean())
    spread = max(float(with_s.std(ddof=0)), float(without_s.std(ddof=0)))
    margin = MECHANICAL_EFFECT_SEED_SPREADS * spread
    helps = without_mae - with_mae > margin
    hurts = with_mae - without_mae > margin
    return Verdict(
        REPRODUCED if helps else NOT_REPRODUCED,
        f"mean test MAE over {len(with_s)} seeds {with_mae:.0f} kg with the mechanical feature, "
        f"{without_mae:.0f} kg without (seed spread {spread:.0f} kg)"
        + ("; the feature makes it worse" if hurts else ""),
    )


# --------------------------------------------------------------------------- stage 06: transfer

# "Less data": the payload counts at or below this are the small fine-tuning budgets on which
# fine-tuning must beat training from scratch.
FEW_PAYLOADS_MAX = 4
# "More data, lower MAE": Spearman's rho between payload count and MAE of the best fine-tuning
# variant's curve is below this (strictly): a clearly falling curve.
FALLING_RHO_MAX = -0.5
# The plateau is judged from this payload count (the thesis's 8) to the largest count ...
PLATEAU_FROM_PAYLOADS = 8
# ... and is flat when the two MAEs differ by less than the larger of their seed spreads and
# this fraction of the MAE at the largest count (strictly); "at 100-200 kg" is
# thesis.THESIS_FINETUNE["plateau_mae_kg_range"], inclusive.
PLATEAU_FLAT_FRACTION = 0.1
# "All layers almost always best": fine-tuning all layers has the lowest MAE at more than this
# share of the payload counts (strictly).
ALL_LAYERS_WIN_SHARE = 0.5


def transfer_beats_specific(
    finetuned: Mapping[str, float], scratch: Mapping[str, float], n_payloads: int
) -> Verdict:
    """Table 4.3 / 5.3: the best fine-tuned model (chosen by validation) has a lower MAE and a
    higher 1%RER (strictly) than the specific architecture trained from scratch on all
    ``n_payloads`` training payloads (``mae_kg`` and ``rer1_pct`` of each, test windows)."""
    better = finetuned["mae_kg"] < scratch["mae_kg"] and finetuned["rer1_pct"] > scratch["rer1_pct"]
    return Verdict(
        REPRODUCED if better else NOT_REPRODUCED,
        f"best fine-tuned model MAE {finetuned['mae_kg']:.0f} kg, 1%RER "
        f"{finetuned['rer1_pct']:.1f} % against the specific architecture from scratch on all "
        f"{n_payloads} payloads {scratch['mae_kg']:.0f} kg, {scratch['rer1_pct']:.1f} %",
    )


def transfer_needs_less_data(
    scratch_mae_kg: Mapping[int, float],
    finetuned_mae_kg: Mapping[int, float],
    seed_sd_kg: float,
) -> Verdict:
    """5.3: at every payload count up to ``FEW_PAYLOADS_MAX`` the from-scratch MAE exceeds the
    best fine-tuned one by more than the mean seed std (strictly): reproduced; at some: partly.
    Both mappings: payload count -> mean test MAE over seeds, in curve order."""
    few = [c for c in scratch_mae_kg if c <= FEW_PAYLOADS_MAX]
    gaps = {c: float(scratch_mae_kg[c] - finetuned_mae_kg[c]) for c in few}
    if all(g > seed_sd_kg for g in gaps.values()):
        verdict = REPRODUCED
    elif any(g > seed_sd_kg for g in gaps.values()):
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    return Verdict(
        verdict,
        "from-scratch minus best fine-tuned MAE at "
        + ", ".join(f"{c} payloads {g:+.0f} kg" for c, g in gaps.items())
        + f" (mean seed sd {seed_sd_kg:.0f} kg)",
    )


def more_finetune_data_lower_mae(rho: float, variant: str) -> Verdict:
    """4.3 / 5.3: the MAE falls with the payload count: Spearman's ``rho`` (count, MAE) of the
    ``variant``'s curve below ``FALLING_RHO_MAX``."""
    return Verdict(
        REPRODUCED if rho < FALLING_RHO_MAX else NOT_REPRODUCED,
        f"Spearman rho(payload count, MAE) = {rho:.2f} for fine-tuning '{variant}'",
    )


def finetune_plateau_after_8_payloads(
    mae_kg: Mapping[int, float], mae_sd_kg: Mapping[int, float]
) -> Verdict | None:
    """4.3: the best variant's curve (payload count -> mean and seed std of the test MAE, counts
    ascending) is flat from ``PLATEAU_FROM_PAYLOADS`` payloads to the largest count (partly) and
    lies in the thesis's plateau range there (reproduced). None when the curve has no count at
    or above ``PLATEAU_FROM_PAYLOADS`` below its largest: nothing to judge."""
    counts = list(mae_kg)
    late = [c for c in counts if c >= PLATEAU_FROM_PAYLOADS]
    if not (len(late) >= 2 or (late and late[0] != counts[-1])):
        return None
    m_from, m_last = float(mae_kg[late[0]]), float(mae_kg[counts[-1]])
    sd_pts = float(pd.Series([mae_sd_kg[late[0]], mae_sd_kg[counts[-1]]], dtype=float).max())
    flat = abs(m_from - m_last) < max(sd_pts, PLATEAU_FLAT_FRACTION * m_last)
    low, high = thesis.THESIS_FINETUNE["plateau_mae_kg_range"]
    in_range = low <= m_last <= high
    if flat and in_range:
        verdict = REPRODUCED
    elif flat:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    return Verdict(
        verdict,
        f"MAE {m_from:.0f} kg at {late[0]} payloads, {m_last:.0f} kg at {counts[-1]} "
        f"(seed sd up to {sd_pts:.0f} kg)",
    )


def finetune_all_layers_best(
    lowest_variant: Sequence[str], best_variant: str, best_n_payloads: int
) -> Verdict:
    """4.3 / 5.3: ``lowest_variant`` names the fine-tuning variant of lowest mean MAE at each
    payload count; "all" winning more than ``ALL_LAYERS_WIN_SHARE`` of them is partly, and the
    best configuration (by validation) fine-tuning all layers as well is reproduced."""
    wins = pd.Series(list(lowest_variant), dtype=object) == "all"
    mostly = wins.mean() > ALL_LAYERS_WIN_SHARE
    if mostly and best_variant == "all":
        verdict = REPRODUCED
    elif mostly:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    return Verdict(
        verdict,
        f"'all' lowest at {int(wins.sum())} of {len(wins)} payload counts; best configuration: "
        f"{best_variant}, {best_n_payloads} payloads",
    )


# --------------------------------------------------------------------------- stage 07: classifiers

# "Finds a pattern": the classifier's score ranks unreliable windows above reliable ones with a
# test AUC above this (strictly; 0.5 is chance). Enough for "partly reproduced".
PATTERN_MIN_AUC = 0.6
# The thesis's CNN: accuracy above 70 % (and, here, above always answering the majority class)
CNN_MIN_ACCURACY_PCT = 70.0
# ... while passing more than half of the unreliable windows (FPR 58.68 % in the thesis).
CNN_MIN_FPR_PCT = 50.0
# The thesis's AE "classifies most windows as reliable" (FPR 94.73 %): FPR above this (strictly).
AE_FAILING_FPR_PCT = 80.0
# The gating rows: the estimator alone is the reference; a gate keeping this share of the
# windows (or more) removes nothing and cannot show the thesis's effect.
GATE_REFERENCE = "estimator alone"
FULL_COVERAGE_PCT = 100.0


@dataclass(frozen=True)
class ClassifierScores:
    """A reliability classifier on the target machine's test windows (Table 4.4 plus AUC)."""

    fpr_pct: float
    accuracy_pct: float
    auc: float | None  # None when the test windows hold one class only

    def auc_text(self) -> str:
        """The AUC for evidence texts, two decimals or n/a."""
        return "n/a" if self.auc is None else f"{self.auc:.2f}"


def cnn_classifier_finds_pattern(cnn: ClassifierScores, chance_pct: float) -> Verdict:
    """4.4 / 5.4: accuracy above ``CNN_MIN_ACCURACY_PCT`` and above the majority-class accuracy
    ``chance_pct`` with FPR above ``CNN_MIN_FPR_PCT``: reproduced; else an AUC above
    ``PATTERN_MIN_AUC``: partly."""
    pattern = cnn.auc is not None and cnn.auc > PATTERN_MIN_AUC
    if cnn.accuracy_pct > max(CNN_MIN_ACCURACY_PCT, chance_pct) and cnn.fpr_pct > CNN_MIN_FPR_PCT:
        verdict = REPRODUCED
    elif pattern:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    return Verdict(
        verdict,
        f"CNN accuracy {cnn.accuracy_pct:.1f} % (always-unreliable {chance_pct:.1f} %), "
        f"FPR {cnn.fpr_pct:.1f} %, AUC {cnn.auc_text()} (threshold-free; 0.5 = no pattern)",
    )


def ae_classifier_fails(ae: ClassifierScores, chance_pct: float) -> Verdict:
    """4.4 / 5.4: the AE lets most unreliable windows through (FPR above
    ``AE_FAILING_FPR_PCT``): reproduced; failing the other way, no better than the majority
    class ``chance_pct`` by rejecting: partly."""
    passes = ae.fpr_pct > AE_FAILING_FPR_PCT
    useless = ae.accuracy_pct <= chance_pct
    if passes:
        verdict = REPRODUCED
    elif useless:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    rejects = ae.fpr_pct <= AE_FAILING_FPR_PCT and useless
    return Verdict(
        verdict,
        f"AE FPR {ae.fpr_pct:.1f} %, accuracy {ae.accuracy_pct:.1f} % (always-unreliable "
        f"{chance_pct:.1f} %), AUC {ae.auc_text()}"
        + ("; it fails, but by rejecting rather than passing windows" if rejects else ""),
    )


def tl_cnn_beats_cnn(
    tl_cnn: ClassifierScores, cnn: ClassifierScores, chance_pct: float, tl_variant: str
) -> Verdict:
    """4.4 / 5.4: a TL-CNN better than the majority class ``chance_pct`` with a lower FPR and a
    higher accuracy than the CNN (strictly): reproduced; one of the two: partly."""
    useful = tl_cnn.accuracy_pct > chance_pct
    lower_fpr = tl_cnn.fpr_pct < cnn.fpr_pct
    higher_accuracy = tl_cnn.accuracy_pct > cnn.accuracy_pct
    if not useful:
        verdict = NOT_REPRODUCED
    elif lower_fpr and higher_accuracy:
        verdict = REPRODUCED
    elif lower_fpr or higher_accuracy:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED
    return Verdict(
        verdict,
        f"TL-CNN ({tl_variant}) FPR {tl_cnn.fpr_pct:.1f} vs {cnn.fpr_pct:.1f} %, accuracy "
        f"{tl_cnn.accuracy_pct:.1f} vs {cnn.accuracy_pct:.1f} %, AUC {tl_cnn.auc_text()} vs "
        f"{cnn.auc_text()}"
        + ("" if useful else "; the TL-CNN is no better than rejecting every window"),
    )


def classifier_gate_redundant(gates: Mapping[str, Mapping[str, float | None]]) -> Verdict:
    """5.6: ``lib.reliability.gate_summary`` per gate, ``GATE_REFERENCE`` first. Every gate that
    removes windows (coverage below ``FULL_COVERAGE_PCT``) and keeps some with a 1%RER no
    higher than the estimator alone: reproduced; some gates: partly."""
    reference = gates[GATE_REFERENCE]["rer1_pct_all"]
    kept = {k: v for k, v in gates.items() if k != GATE_REFERENCE}
    lower = [
        k
        for k, v in kept.items()
        if v["rer1_pct_kept"] is not None
        and v["coverage_pct"] < FULL_COVERAGE_PCT
        and v["rer1_pct_kept"] <= reference
    ]
    if len(lower) == len(kept):
        verdict = REPRODUCED
    elif lower:
        verdict = PARTLY
    else:
        verdict = NOT_REPRODUCED

    def kept_rer(v: Mapping[str, float | None]) -> str:
        return "n/a" if v["rer1_pct_kept"] is None else f"{v['rer1_pct_kept']:.1f} %"

    return Verdict(
        verdict,
        f"estimator alone 1%RER {reference:.1f} %; "
        + "; ".join(
            f"{k}: coverage {v['coverage_pct']:.1f} %, 1%RER of kept {kept_rer(v)}"
            for k, v in kept.items()
        ),
    )
