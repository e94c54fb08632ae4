# Thesis profile: the thesis's scale (about 2 h of logs per machine, full model widths,
# stride 1). Meant for a machine with a GPU and many cores; hours of CPU time otherwise.
cluster:
  workers: 8
windows:
  stride: 1
simulate:
  hours_per_machine: 5.0 # >= 2 sessions (180-600 s) per loading: 22 loadings
  hours_overrides: {L120H: 10.0} # 46 loadings
  session_s: [180.0, 600.0]
  n_payloads: 22
  n_payloads_overrides: {L120H: 46}
  step_hz: 1000.0
feature_importance:
  train_seeds: [0, 1, 2]
  max_train_windows: null
mechanical:
  n_starts: 16
specific:
  width: 1.0 # the thesis's widths (about 3.7 M parameters)
  n_trials: 100
  search_epochs: 27 # Hyperband brackets 1, 3, 9, 27 epochs
  search_max_train_windows: null # every window, every epoch
  epochs: 60
  patience: 8
  max_train_windows: null
  max_val_windows: null
  final_seeds: [0, 1, 2]
  scaling_fractions: [0.125, 0.25, 0.5, 1.0]
transfer:
  finetune_variants: [all, five, four]
  general_epochs: 60
  general_patience: 8
  general_max_train_windows: null
  payload_counts: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]
  sequence_fractions: [0.05, 0.1, 0.2, 0.4, 0.7, 1.0]
  finetune_epochs: 40
  finetune_patience: 6
  finetune_max_train_windows: null
  max_val_windows: null
  curve_seeds: [0, 1, 2]
classifiers:
  label_folds: 5
  label_epochs: 20
  label_max_train_windows: null
  epochs: 60
  patience: 8
  max_train_windows: null
  ae_epochs: 60
  tl_finetune_epochs: 20
lifts:
  member_seeds: [0, 1, 2, 3, 4]
  epochs: 60
  patience: 8
  max_train_windows: null
  max_val_windows: null
universal: # every window and lift at stride 1 (windows.stride), full training
  seeds: [0, 1, 2]
  general_epochs: 60
  general_patience: 8
  general_max_train_windows: null
  general_max_val_windows: null
  finetune_epochs: 20
  finetune_patience: 5
  scratch_epochs: 60
  max_train_windows: null
  max_val_windows: null
  max_test_windows: null
  trees_max_train_windows: null
