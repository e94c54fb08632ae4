"""The thesis verdicts: each rule at and around its named thresholds."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from lib import verdicts as vd


def test_verdict_rejects_unknown_labels() -> None:
    with pytest.raises(ValueError, match="unknown verdict"):
        vd.Verdict("maybe", "x")
    assert vd.Verdict(vd.REPRODUCED, "e").to_dict() == {"verdict": "reproduced", "evidence": "e"}


# ------------------------------------------------------------------------ stage 02: autocorrelation


@pytest.mark.parametrize(
    ("peak_lag", "expected"),
    [(40, vd.REPRODUCED), (60, vd.REPRODUCED), (50, vd.REPRODUCED), (39, vd.NOT_REPRODUCED),
     (61, vd.NOT_REPRODUCED), (0, vd.NOT_REPRODUCED), (30, vd.NOT_REPRODUCED)],
)  # fmt: skip
def test_boom_period_within_twenty_percent_of_the_thesis_lag(peak_lag: int, expected: str) -> None:
    verdict = vd.boom_period_reproduced(peak_lag, thesis_lag=50)
    assert verdict.verdict == expected
    assert verdict.evidence == f"dominant peak at lag {peak_lag} (thesis 50, ±20 %)"


def test_boom_period_defaults_to_the_thesis_lag() -> None:
    assert vd.boom_period_reproduced(50).verdict == vd.REPRODUCED
    assert vd.boom_period_reproduced(30).verdict == vd.NOT_REPRODUCED


# --------------------------------------------------------------------- stage 03: feature importance

TOL = vd.CORRELATION_TOLERANCE


@pytest.mark.parametrize(
    ("r_pressure", "expected"),
    [(0.6, vd.REPRODUCED), (0.6 - TOL + 1e-6, vd.REPRODUCED), (0.6 + TOL - 1e-6, vd.REPRODUCED),
     (0.6 - TOL - 1e-6, vd.PARTLY), (0.6 + TOL + 1e-6, vd.PARTLY), (0.33, vd.PARTLY),
     (-0.9, vd.PARTLY)],
)  # fmt: skip
def test_positive_pressure_most_correlated_at_the_tolerance(
    r_pressure: float, expected: str
) -> None:
    correlation = {"payload_mass": 1.0, "tilt_angle": 0.2, "positive_pressure": r_pressure}
    verdict = vd.positive_pressure_most_correlated(correlation)
    assert verdict.verdict == expected
    assert (
        verdict.evidence == f"most correlated: Positive pressure, r = {r_pressure:.3f} (thesis 0.6)"
    )


def test_another_feature_most_correlated_is_not_reproduced() -> None:
    correlation = {"payload_mass": 1.0, "positive_pressure": 0.3, "tilt_angle": -0.31}
    verdict = vd.positive_pressure_most_correlated(correlation)
    assert verdict.verdict == vd.NOT_REPRODUCED
    assert verdict.evidence == "most correlated: Tilt angle, r = -0.310 (thesis 0.6)"


def test_most_correlated_skips_payload_and_nan_and_keeps_order_on_ties() -> None:
    assert vd.most_correlated({"payload_mass": 1.0, "boom_angle": 0.2, "tilt_angle": -0.2}) == (
        "boom_angle",
        0.2,
    )
    assert vd.most_correlated({"roll_angle": float("nan"), "tilt_angle": 0.1}) == (
        "tilt_angle",
        0.1,
    )
    with pytest.raises(ValueError, match="no feature"):
        vd.most_correlated({"payload_mass": 1.0})


def _shuffle_summary(rows: dict[str, tuple[float, float, float, float]]) -> pd.DataFrame:
    """feature -> (increase_kg, increase_pct, between_models_std, within_std)."""
    columns = ["increase_kg", "increase_pct", "between_models_std", "within_std"]
    return pd.DataFrame.from_dict(rows, orient="index", columns=columns)


def test_negligible_shuffling_at_one_percent_and_at_the_spread() -> None:
    pct = vd.DISPENSABLE_MAX_INCREASE_PCT
    summary = _shuffle_summary(
        {
            "below": (5.0, pct - 1e-9, 1.0, 9.0),
            "at": (5.0, pct, 1.0, 9.0),
            "spread_equal": (5.0, 0.1, 5.0, 0.0),
            "negative_stable": (-5.0, -0.1, 4.9, 0.0),
            "one_model": (5.0, 0.1, np.nan, 4.0),  # spread falls back to within-network std
            "one_model_noisy": (5.0, 0.1, np.nan, 6.0),
            "no_spread_at_all": (5.0, 0.1, np.nan, np.nan),
        }
    )
    flags = vd.negligible_shuffling(summary)
    assert flags.dispensable.to_dict() == {
        "below": True, "at": False, "spread_equal": True, "negative_stable": True,
        "one_model": True, "one_model_noisy": True, "no_spread_at_all": True,
    }  # fmt: skip
    assert flags.stable.to_dict() == {
        "below": True, "at": True, "spread_equal": False, "negative_stable": True,
        "one_model": True, "one_model_noisy": False, "no_spread_at_all": False,
    }  # fmt: skip


FEATURES = ["roll_angle_rad", "pitch_acceleration_rad_s2", "linear_acceleration_m_s2"]


@pytest.mark.parametrize(
    ("pitch_pct", "linear_pct", "expected"),
    [(0.5, 0.9, vd.REPRODUCED), (0.5, 1.0, vd.PARTLY), (1.0, 0.5, vd.PARTLY),
     (1.0, 3.0, vd.NOT_REPRODUCED)],
)  # fmt: skip
def test_unimportant_accelerations_at_the_one_percent_boundary(
    pitch_pct: float, linear_pct: float, expected: str
) -> None:
    summary = _shuffle_summary(
        {
            "linear_acceleration_m_s2": (10.0 * linear_pct, linear_pct, 1.0, 2.0),
            "roll_angle_rad": (300.0, 30.0, 10.0, 5.0),
            "pitch_acceleration_rad_s2": (10.0 * pitch_pct, pitch_pct, 1.0, 2.0),
        }
    )
    verdict = vd.linear_and_pitch_acceleration_unimportant(summary, FEATURES)
    assert verdict.verdict == expected
    assert verdict.evidence == (  # in the order of ``features``, not of the summary
        f"shuffling increase Pitch acceleration {10 * pitch_pct:+.0f} kg ({pitch_pct:.1f} % of "
        f"baseline), Linear acceleration {10 * linear_pct:+.0f} kg ({linear_pct:.1f} % of baseline)"
    )


def test_an_unstable_small_effect_does_not_reproduce() -> None:
    summary = _shuffle_summary(
        {
            "pitch_acceleration_rad_s2": (2.0, 0.2, 3.0, 1.0),  # spread above the effect
            "linear_acceleration_m_s2": (-2.0, -0.2, 1.0, 1.0),
        }
    )
    verdict = vd.linear_and_pitch_acceleration_unimportant(summary, FEATURES[1:])
    assert verdict.verdict == vd.PARTLY
    assert "Linear acceleration -2 kg (-0.2 % of baseline)" in verdict.evidence


def test_unimportant_accelerations_need_one_of_them() -> None:
    summary = _shuffle_summary({"roll_angle_rad": (1.0, 0.1, 0.0, 0.0)})
    with pytest.raises(ValueError, match="linear_acceleration"):
        vd.linear_and_pitch_acceleration_unimportant(summary, ["roll_angle_rad"])


# --------------------------------------------------------------------------- stage 04: mechanical

FS_KG = 10_000.0  # ±1 % FS = ±100 kg


@pytest.mark.parametrize(
    ("mape_max", "median_kg", "expected", "where"),
    [(2.29, -99.9, vd.REPRODUCED, "within"), (1.0 + 1e-9, 99.9, vd.REPRODUCED, "within"),
     (2.29, -220.0, vd.PARTLY, "outside"), (2.29, 100.0, vd.PARTLY, "outside"),
     (1.0, 0.0, vd.NOT_REPRODUCED, "within"), (0.5, 500.0, vd.NOT_REPRODUCED, "outside")],
)  # fmt: skip
def test_mechanical_alone_unreliable_at_its_boundaries(
    mape_max: float, median_kg: float, expected: str, where: str
) -> None:
    regression = {"mae_kg": 1.0, "mape_max_pct": mape_max, "rer1_pct": 27.67}
    verdict = vd.mechanical_alone_unreliable(regression, median_kg, FS_KG)
    assert verdict.verdict == expected
    assert verdict.evidence == (
        f"MAPE_max {mape_max:.2f} % (target < 1 %), 1%RER 27.67 %, "
        f"median error {median_kg:+.0f} kg ({where} ±1 % FS)"
    )


def test_mechanical_evidence_is_the_committed_sentence() -> None:
    regression = {"mape_max_pct": 2.2912, "rer1_pct": 27.6701}
    verdict = vd.mechanical_alone_unreliable(regression, -220.3, 12_500.0)
    assert verdict.to_dict() == {
        "verdict": "partly reproduced",
        "evidence": "MAPE_max 2.29 % (target < 1 %), 1%RER 27.67 %, median error -220 kg "
        "(outside ±1 % FS)",
    }


# --------------------------------------------------------------------------- stage 05: specific


@pytest.mark.parametrize(
    ("mape_max_pct", "expected"),
    [(0.99, vd.NOT_REPRODUCED), (1.0, vd.REPRODUCED), (1.01, vd.REPRODUCED)],
)
def test_specific_misses_the_target_from_one_percent_on(mape_max_pct: float, expected: str) -> None:
    assert vd.specific_misses_1pct_target(mape_max_pct).verdict == expected


def test_specific_target_evidence_is_the_committed_sentence() -> None:
    assert vd.specific_misses_1pct_target(5.388552056571995).to_dict() == {
        "verdict": "reproduced",
        "evidence": "MAPE_max 5.39 % (thesis 1.24 %, target < 1 %)",
    }


@pytest.mark.parametrize(
    ("mae_kg", "rer1_pct", "expected"),
    [
        (99.0, 51.0, vd.REPRODUCED),
        (100.0, 51.0, vd.NOT_REPRODUCED),  # equal MAE is not better
        (99.0, 50.0, vd.NOT_REPRODUCED),  # equal 1%RER is not better
        (101.0, 60.0, vd.NOT_REPRODUCED),
    ],
)
def test_specific_beats_mechanical_on_both_metrics_strictly(
    mae_kg: float, rer1_pct: float, expected: str
) -> None:
    mechanical = {"mae_kg": 100.0, "rer1_pct": 50.0}
    specific = {"mae_kg": mae_kg, "rer1_pct": rer1_pct}
    assert vd.specific_beats_mechanical(specific, mechanical).verdict == expected


def test_specific_beats_mechanical_evidence_is_the_committed_sentence() -> None:
    verdict = vd.specific_beats_mechanical(
        {"mae_kg": 673.5690070714993, "rer1_pct": 20.059288537549406},
        {"mae_kg": 285.72233117145043, "rer1_pct": 27.66798418972332},
    )
    assert verdict.to_dict() == {
        "verdict": "not reproduced",
        "evidence": "same test windows: MAE 674 vs 286 kg, 1%RER 20.1 vs 27.7 %",
    }


@pytest.mark.parametrize(
    ("with_mae", "without_mae", "expected", "worse"),
    [
        ([100.0, 110.0], [110.0, 110.0], vd.NOT_REPRODUCED, False),  # gain 5 = spread 5
        ([100.0, 110.0], [112.0, 112.0], vd.REPRODUCED, False),  # gain 7 > spread 5
        ([100.0, 100.0], [100.0, 120.0], vd.NOT_REPRODUCED, False),  # the larger spread counts
        ([100.0, 100.0], [104.0, 116.0], vd.REPRODUCED, False),  # gain 10 > spread 6
        ([120.0, 120.0], [110.0, 110.0], vd.NOT_REPRODUCED, True),
        ([100.0, 120.0], [100.0, 100.0], vd.NOT_REPRODUCED, False),  # worse by 10 = spread
    ],
)
def test_mechanical_feature_helps_beyond_the_seed_spread(
    with_mae: list[float], without_mae: list[float], expected: str, worse: bool
) -> None:
    verdict = vd.mechanical_helps_as_feature(with_mae, without_mae)
    assert verdict.verdict == expected
    assert verdict.evidence.endswith("; the feature makes it worse") is worse


def test_mechanical_feature_evidence_is_the_committed_sentence() -> None:
    verdict = vd.mechanical_helps_as_feature(
        [680.0774981514326, 673.5690070714993], [1438.9 - 339.0, 1438.9 + 339.0]
    )
    assert verdict.to_dict() == {
        "verdict": "reproduced",
        "evidence": "mean test MAE over 2 seeds 677 kg with the mechanical feature, 1439 kg "
        "without (seed spread 339 kg)",
    }


# --------------------------------------------------------------------------- stage 06: transfer


@pytest.mark.parametrize(
    ("mae_kg", "rer1_pct", "expected"),
    [
        (99.0, 51.0, vd.REPRODUCED),
        (100.0, 51.0, vd.NOT_REPRODUCED),
        (99.0, 50.0, vd.NOT_REPRODUCED),
    ],
)
def test_transfer_beats_specific_on_both_metrics_strictly(
    mae_kg: float, rer1_pct: float, expected: str
) -> None:
    scratch = {"mae_kg": 100.0, "rer1_pct": 50.0}
    verdict = vd.transfer_beats_specific({"mae_kg": mae_kg, "rer1_pct": rer1_pct}, scratch, 9)
    assert verdict.verdict == expected


def test_transfer_beats_specific_evidence_is_the_committed_sentence() -> None:
    verdict = vd.transfer_beats_specific(
        {"mae_kg": 761.7699197303401, "rer1_pct": 20.55335968379447},
        {"mae_kg": 632.3551973764311, "rer1_pct": 33.3201581027668},
        13,
    )
    assert verdict.to_dict() == {
        "verdict": "not reproduced",
        "evidence": "best fine-tuned model MAE 762 kg, 1%RER 20.6 % against the specific "
        "architecture from scratch on all 13 payloads 632 kg, 33.3 %",
    }


@pytest.mark.parametrize(
    ("gaps", "expected"),
    [
        ({1: 60.0, 2: 60.0, 4: 60.0}, vd.REPRODUCED),
        ({1: 60.0, 2: 50.0, 4: 60.0}, vd.PARTLY),  # a gap of exactly one sd does not count
        ({1: 50.0, 2: 50.0, 4: -10.0}, vd.NOT_REPRODUCED),
        ({1: 60.0, 2: 60.0, 4: 60.0, 8: -500.0}, vd.REPRODUCED),  # 8 payloads: not "few"
        ({1: 10.0, 2: 10.0, 5: 900.0}, vd.NOT_REPRODUCED),
    ],
)
def test_transfer_needs_less_data_up_to_four_payloads(gaps: dict, expected: str) -> None:
    finetuned = {c: 1000.0 for c in gaps}
    scratch = {c: 1000.0 + g for c, g in gaps.items()}
    assert vd.transfer_needs_less_data(scratch, finetuned, 50.0).verdict == expected


def test_transfer_needs_less_data_evidence_is_the_committed_sentence() -> None:
    scratch = {1: 2150.4913803885875, 2: 1223.6633185931255, 4: 1087.563564718391, 8: 950.7}
    finetuned = {1: 4460.075973501436, 2: 1001.6663523807356, 4: 973.8029813027665, 8: 1053.3}
    verdict = vd.transfer_needs_less_data(scratch, finetuned, 620.124790486284)
    assert verdict.to_dict() == {
        "verdict": "not reproduced",
        "evidence": "from-scratch minus best fine-tuned MAE at 1 payloads -2310 kg, 2 payloads "
        "+222 kg, 4 payloads +114 kg (mean seed sd 620 kg)",
    }


@pytest.mark.parametrize(
    ("rho", "expected"),
    [(-0.51, vd.REPRODUCED), (-0.5, vd.NOT_REPRODUCED), (0.3, vd.NOT_REPRODUCED)],
)
def test_more_data_lower_mae_below_minus_one_half(rho: float, expected: str) -> None:
    assert vd.more_finetune_data_lower_mae(rho, "all").verdict == expected


def test_more_data_evidence_is_the_committed_sentence() -> None:
    assert vd.more_finetune_data_lower_mae(-0.7, "four").evidence == (
        "Spearman rho(payload count, MAE) = -0.70 for fine-tuning 'four'"
    )


@pytest.mark.parametrize(
    ("m_from", "m_last", "sd", "expected"),
    [
        (164.0, 150.0, 0.0, vd.REPRODUCED),  # within 10 % of 150 kg, in 100-200 kg
        (165.0, 150.0, 0.0, vd.NOT_REPRODUCED),  # exactly 10 %: not flat
        (189.0, 150.0, 40.0, vd.REPRODUCED),  # the seed spread is the larger tolerance
        (190.0, 150.0, 40.0, vd.NOT_REPRODUCED),
        (310.0, 300.0, 0.0, vd.PARTLY),  # flat, but above the thesis's range
        (205.0, 200.0, 0.0, vd.REPRODUCED),  # the range is inclusive
    ],
)
def test_plateau_flat_within_spread_or_ten_percent(
    m_from: float, m_last: float, sd: float, expected: str
) -> None:
    mae = {1: 3000.0, 8: m_from, 13: m_last}
    verdict = vd.finetune_plateau_after_8_payloads(mae, {1: 900.0, 8: sd, 13: float("nan")})
    assert verdict.verdict == expected


def test_plateau_needs_a_count_from_eight_below_the_last() -> None:
    sd = {1: 1.0, 4: 1.0, 8: 1.0, 13: 1.0}
    assert vd.finetune_plateau_after_8_payloads({1: 9.0, 4: 9.0, 8: 9.0}, sd) is None
    assert vd.finetune_plateau_after_8_payloads({1: 9.0, 4: 9.0}, sd) is None
    assert vd.finetune_plateau_after_8_payloads({1: 9.0, 8: 150.0, 13: 150.0}, sd) is not None


def test_plateau_evidence_is_the_committed_sentence() -> None:
    mae = {1: 4460.1, 2: 1001.7, 4: 973.8, 8: 1218.0039237931503, 13: 743.6766768437394}
    sd = {1: 2047.2, 2: 27.6, 4: 143.0, 8: 152.67332418214977, 13: 25.587709477541125}
    assert vd.finetune_plateau_after_8_payloads(mae, sd).to_dict() == {
        "verdict": "not reproduced",
        "evidence": "MAE 1218 kg at 8 payloads, 744 kg at 13 (seed sd up to 153 kg)",
    }


@pytest.mark.parametrize(
    ("lowest", "best", "expected"),
    [
        (["all", "all", "five"], "all", vd.REPRODUCED),
        (["all", "all", "five"], "five", vd.PARTLY),
        (["all", "all", "five", "four"], "all", vd.NOT_REPRODUCED),  # half is not most
        (["five", "four", "five"], "all", vd.NOT_REPRODUCED),
    ],
)
def test_all_layers_best_at_more_than_half_the_counts(
    lowest: list[str], best: str, expected: str
) -> None:
    assert vd.finetune_all_layers_best(lowest, best, 12).verdict == expected


def test_all_layers_evidence_is_the_committed_sentence() -> None:
    verdict = vd.finetune_all_layers_best(["four", "four", "four", "all", "four"], "four", 13)
    assert verdict.to_dict() == {
        "verdict": "not reproduced",
        "evidence": "'all' lowest at 1 of 5 payload counts; best configuration: four, 13 payloads",
    }


# --------------------------------------------------------------------------- stage 07: classifiers

COMMITTED_CHANCE_PCT = 79.44664031620553
COMMITTED_CNN = vd.ClassifierScores(1.1194029850746268, 78.99209486166008, 0.48642460773057794)


@pytest.mark.parametrize(
    ("accuracy", "fpr", "auc", "chance", "expected"),
    [
        (70.1, 50.1, None, 60.0, vd.REPRODUCED),
        (70.0, 50.1, None, 60.0, vd.NOT_REPRODUCED),  # accuracy must exceed 70 %
        (70.1, 50.0, None, 60.0, vd.NOT_REPRODUCED),  # and FPR 50 %
        (80.0, 60.0, None, 80.0, vd.NOT_REPRODUCED),  # and the majority class
        (80.0, 60.0, 0.61, 85.0, vd.PARTLY),  # a pattern all the same
        (60.0, 10.0, 0.6, 50.0, vd.NOT_REPRODUCED),  # AUC 0.6 is not yet a pattern
    ],
)
def test_cnn_finds_pattern_at_its_thresholds(
    accuracy: float, fpr: float, auc: float | None, chance: float, expected: str
) -> None:
    cnn = vd.ClassifierScores(fpr, accuracy, auc)
    assert vd.cnn_classifier_finds_pattern(cnn, chance).verdict == expected


def test_cnn_evidence_is_the_committed_sentence() -> None:
    assert vd.cnn_classifier_finds_pattern(COMMITTED_CNN, COMMITTED_CHANCE_PCT).to_dict() == {
        "verdict": "not reproduced",
        "evidence": "CNN accuracy 79.0 % (always-unreliable 79.4 %), FPR 1.1 %, AUC 0.49 "
        "(threshold-free; 0.5 = no pattern)",
    }
    assert vd.ClassifierScores(1.0, 2.0, None).auc_text() == "n/a"


@pytest.mark.parametrize(
    ("fpr", "accuracy", "expected", "rejecting"),
    [
        (80.1, 10.0, vd.REPRODUCED, False),
        (80.0, 10.0, vd.PARTLY, True),  # 80 % is not "most"; fails by rejecting instead
        (80.0, 70.0, vd.PARTLY, True),  # accuracy equal to the majority class: useless
        (80.0, 70.1, vd.NOT_REPRODUCED, False),
        (float("nan"), 10.0, vd.PARTLY, False),  # no unreliable window: FPR undefined
    ],
)
def test_ae_fails_above_eighty_percent_fpr(
    fpr: float, accuracy: float, expected: str, rejecting: bool
) -> None:
    verdict = vd.ae_classifier_fails(vd.ClassifierScores(fpr, accuracy, 0.5), 70.0)
    assert verdict.verdict == expected
    assert verdict.evidence.endswith("by rejecting rather than passing windows") is rejecting


def test_ae_evidence_is_the_committed_sentence() -> None:
    ae = vd.ClassifierScores(0.0, 79.44664031620553, 0.5513487849215462)
    assert vd.ae_classifier_fails(ae, COMMITTED_CHANCE_PCT).to_dict() == {
        "verdict": "partly reproduced",
        "evidence": "AE FPR 0.0 %, accuracy 79.4 % (always-unreliable 79.4 %), AUC 0.55; it "
        "fails, but by rejecting rather than passing windows",
    }


@pytest.mark.parametrize(
    ("fpr", "accuracy", "expected"),
    [
        (40.0, 76.0, vd.REPRODUCED),
        (40.0, 75.0, vd.PARTLY),  # equal accuracy: only the FPR is better
        (50.0, 76.0, vd.PARTLY),  # equal FPR: only the accuracy is better
        (50.0, 75.0, vd.NOT_REPRODUCED),
        (10.0, 70.0, vd.NOT_REPRODUCED),  # no better than the majority class (70 %)
    ],
)
def test_tl_cnn_beats_cnn_strictly_and_beats_chance(
    fpr: float, accuracy: float, expected: str
) -> None:
    cnn = vd.ClassifierScores(50.0, 75.0, 0.7)
    verdict = vd.tl_cnn_beats_cnn(vd.ClassifierScores(fpr, accuracy, 0.7), cnn, 70.0, "x")
    assert verdict.verdict == expected
    assert verdict.evidence.endswith("no better than rejecting every window") is (accuracy <= 70)


def test_tl_cnn_evidence_is_the_committed_sentence() -> None:
    tl = vd.ClassifierScores(0.0, 79.44664031620553, 0.519902171833142)
    verdict = vd.tl_cnn_beats_cnn(tl, COMMITTED_CNN, COMMITTED_CHANCE_PCT, "fine-tuned")
    assert verdict.to_dict() == {
        "verdict": "not reproduced",
        "evidence": "TL-CNN (fine-tuned) FPR 0.0 vs 1.1 %, accuracy 79.4 vs 79.0 %, AUC 0.52 vs "
        "0.49; the TL-CNN is no better than rejecting every window",
    }


def _gate(coverage: float, rer_kept: float | None) -> dict[str, float | None]:
    return {"coverage_pct": coverage, "rer1_pct_all": 50.0, "rer1_pct_kept": rer_kept}


@pytest.mark.parametrize(
    ("gated", "expected"),
    [
        ([_gate(60.0, 50.0), _gate(10.0, 40.0)], vd.REPRODUCED),  # equal 1%RER counts
        ([_gate(60.0, 50.1), _gate(10.0, 40.0)], vd.PARTLY),
        ([_gate(100.0, 40.0), _gate(10.0, 40.0)], vd.PARTLY),  # keeping all removes nothing
        ([_gate(0.0, None), _gate(10.0, 60.0)], vd.NOT_REPRODUCED),
    ],
)
def test_gate_redundant_when_every_gate_lowers_the_kept_rer(gated: list, expected: str) -> None:
    gates = {"estimator alone": _gate(100.0, 50.0)}
    gates.update({f"gated by {k}": g for k, g in zip(("CNN", "AE"), gated, strict=True)})
    assert vd.classifier_gate_redundant(gates).verdict == expected


def test_gate_evidence_is_the_committed_sentence() -> None:
    alone = {"coverage_pct": 100.0, "rer1_pct_all": 20.55335968379447, "rer1_pct_kept": 20.5533}
    gates = {
        "estimator alone": alone,
        "gated by CNN": {**alone, "coverage_pct": 1.3241106719367588, "rer1_pct_kept": 32.8358},
        "gated by AE": {**alone, "coverage_pct": 0.0, "rer1_pct_kept": None},
        "gated by TL-CNN": {**alone, "coverage_pct": 0.0, "rer1_pct_kept": None},
    }
    assert vd.classifier_gate_redundant(gates).to_dict() == {
        "verdict": "not reproduced",
        "evidence": "estimator alone 1%RER 20.6 %; gated by CNN: coverage 1.3 %, 1%RER of kept "
        "32.8 %; gated by AE: coverage 0.0 %, 1%RER of kept n/a; gated by TL-CNN: coverage "
        "0.0 %, 1%RER of kept n/a",
    }
