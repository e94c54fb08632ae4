# Smoke profile: every stage end to end in a few minutes (tests and CI use it).
simulate:
  hours_per_machine: 0.1 # >= 3 regular logs per machine besides two ~70 s calibration sessions: a val log each
  hours_overrides: {L120H: 0.12} # room for the two ~70 s calibration sessions and a held-out loading
  session_s: [40.0, 60.0]
  n_payloads: 3
  n_payloads_overrides: {L120H: 3}
  batch_size: 16
windows:
  stride: 8
feature_importance:
  epochs: 2
  train_seeds: [0]
  shuffle_seeds: [0]
  shuffle_repeats: 1
  max_train_windows: 3000
mechanical:
  n_starts: 3
specific:
  n_trials: 3
  search_epochs: 2
  search_max_train_windows: 1500
  epochs: 2
  patience: 1
  max_train_windows: 2000
  final_seeds: [0]
  scaling_fractions: [0.5, 1.0]
transfer:
  general_epochs: 2
  general_patience: 1
  general_max_train_windows: 2000
  payload_counts: [1]
  sequence_fractions: [0.5, 1.0]
  finetune_epochs: 2
  finetune_patience: 1
  finetune_max_train_windows: 1000
  curve_seeds: [0]
  scaling_fractions: [0.5, 1.0]
classifiers:
  label_folds: 2
  label_epochs: 1
  label_max_train_windows: 1000
  epochs: 2
  patience: 1
  max_train_windows: 2000
  ae_epochs: 2
  tl_finetune_epochs: 1
lifts:
  member_seeds: [0, 1]
  epochs: 1
  patience: 1
  max_train_windows: 1000
  max_val_windows: 1000
  latency_samples: 200
universal:
  seeds: [0, 1]
  payload_counts: [1]
  general_epochs: 1
  general_patience: 1
  general_max_train_windows: 500
  general_max_val_windows: 500
  finetune_epochs: 1
  finetune_patience: 1
  scratch_epochs: 1
  max_train_windows: 300
  max_val_windows: 300
  max_test_windows: 500
  trees_max_train_windows: 2000
