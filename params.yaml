# Default profile: the whole `dvc repro` within 30 min on a 2-core CPU.
# Other profiles (profiles/*.yaml) overlay this file; see README "Parameter profiles".
profile: default
seed: 20240611
threads: 2 # torch CPU threads of the model stages (the 2-core reference machine)
cluster: # where simulate's session batches and decode's logs run (lib.cluster, Dask distributed)
  workers: 2 # local Dask worker processes (1: everything in the notebook's own process)
  scheduler: null # or a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (README "Scale-out")

windows: # the 20-step windows every model stage uses (thesis 3.5.2)
  length: 20
  stride: 4 # thesis profile: 1

split: # each machine's logs: train / validation / two test views (lib.splits)
  test_fraction: 0.2 # test view (i), the thesis's random split by log (3.5.2): its loadings repeat in training
  val_fraction: 0.15 # of all regular logs, rounded up; stratified by scenario and payload: every scenario is validated
  held_out_fraction: 0.15 # of the loadings: test view (ii), payload levels never trained or validated on

# Sensor features the model stages use, set by hand from 03_feature_importance's
# recommendation (no stage writes this file): it drops pitch velocity and negative pressure
# (below 1 % of the baseline MAE and stable across seeds). Thesis: dropped linear and pitch
# acceleration, which here are not negligible.
features:
  - roll_angle_rad
  - pitch_angle_rad
  - pitch_acceleration_rad_s2
  - linear_acceleration_m_s2
  - tilt_angle_rad
  - boom_angle_rad
  - boom_velocity_rad_s
  - boom_acceleration_rad_s2
  - positive_pressure_pa

simulate:
  machines: [L60H, L90H, L120H, L150H, L180H, L220H, L260H, L350H]
  hours_per_machine: 1.5 # per machine, calibration sessions included (>= 20 loadings x 2 sessions)
  hours_overrides: {L120H: 3.0} # the thesis's L120H had the most data (3.2)
  session_s: [60.0, 180.0] # session length range
  n_payloads: 21 # distinct payload levels (loadings) per machine, 0 kg included
  n_payloads_overrides: {L120H: 42} # >= 40 L120H loadings: curves (4.3), held-out loadings
  include_fig34: true # the thesis's Figure 3.4 session (L60H, 3 636 kg, 3 lifts at idle)
  scenario_weights: null # null: lib.sim.planning.DEFAULT_SCENARIO_WEIGHTS
  step_hz: 500.0 # integration step of the truth model (thesis profile: 1000)
  out_hz: 250.0 # truth handed to the sensor models
  truth_hz: 40.0 # ground-truth files (data/truth), read by no later stage
  log_suffix: .log # .log (candump -l), .log.gz, .asc or .blf
  batch_size: 16 # sessions per task (one kernel call); small tasks keep the workers evenly busy
  frame_loss_rate: 1.0e-4 # CAN frames that never reach the logger

decode:
  raw_dir: data/raw # logs, DBC, manifest.csv, machines.csv; point at your own (README)
  dbc: fleet.dbc # file name inside raw_dir
  rate_hz: 40.0 # the thesis's sample rate: every signal on one grid
  method: linear # linear interpolation at the grid instants, or zoh (zero-order hold)
  max_gap_s: 0.25 # a signal silent for longer is a gap: NaN + gap mask, never interpolated
  signals: # feature (SI) <- DBC message and signal; another DBC needs only this table
    roll_angle_rad: {message: SSI2_BODY, signal: RollAngle}
    pitch_angle_rad: {message: SSI2_BODY, signal: PitchAngle}
    pitch_velocity_rad_s: {message: ARI_BODY, signal: PitchRate}
    pitch_acceleration_rad_s2: {message: ANGACC_BODY, signal: PitchAngAcc}
    linear_acceleration_m_s2: {message: ACCS_BODY, signal: LongitudinalAcc}
    tilt_angle_rad: {message: SSI2_TILT, signal: PitchAngle}
    boom_angle_rad: {message: SSI2_BOOM, signal: PitchAngle}
    boom_velocity_rad_s: {message: ARI_BOOM, signal: PitchRate}
    boom_acceleration_rad_s2: {message: ANGACC_BOOM, signal: PitchAngAcc}
    positive_pressure_pa: {message: HYDP_HEAD, signal: Pressure}
    negative_pressure_pa: {message: HYDP_ROD, signal: Pressure}

autocorrelation:
  signal: boom_acceleration_rad_s2 # the thesis's Figure 3.5 signal
  max_lag: 160 # samples at 40 Hz (4 s)
  figure_machine: L60H

feature_importance:
  machine: L120H # the thesis developed its models on the L120H (3.2)
  epochs: 24
  batch_size: 256
  learning_rate: 0.001
  patience: 4
  train_seeds: [0, 1] # one network per seed (thesis profile: 3)
  shuffle_seeds: [0, 1] # permutation seeds per network
  shuffle_repeats: 3
  max_shuffle_windows: 6000 # test windows the shuffling runs on (a seeded random subset)
  max_train_windows: 12000 # per epoch (a fresh random subset each epoch)

mechanical: # thesis 3.1 torque-balance model, calibrated per machine from its own two lifts
  machine: L120H # Table 4.1 is reported for this machine; every machine gets the feature
  estimates_dir: data/mechanical # per-log estimates (the deep models' mechanical feature) + calibration.json
  stop_margin_deg: 5.0 # samples within this of the lower end stop are not weighed
  fixed: {} # held parameters; the rod/head area ratio is fitted: the calibration's lowering holds keep rod pressure
  n_starts: 8 # Levenberg-Marquardt starts
  # Kalman filter (thesis 3.5.4): payload as a random walk, R from the calibration residual.
  # The payload is constant between loading and dumping: 0.5 % FS/sqrt(s) lets the filter move
  # 1 % FS in 4 s; innovations beyond 3 sigma (friction breakaway, bumps) are not weighed.
  # Chosen among 3/1/0.3/0.1 % and gate on/off by MAE on the L120H *training* logs, not test.
  process_fraction_per_sqrt_s: 0.005
  min_measurement_fraction: 0.005 # measurement std floor, of full scale
  gate_sigma: 3.0
  # Version 2 (issue 21, lib.mechanics_v2): the same balance plus direction-dependent seal/pin
  # friction with a memory of the last motion at rest, and the hose loss with flow; fitted on
  # the sessions' raise, hold and lowering samples. Validation MAE picks v1 or v2 per machine.
  v2:
    fixed: {pin_friction_fraction: 0.0} # pins ~collinear with seal c
    rest_band_deg_s: 1.0 # |boom rate| below this (0.25 s trailing mean) is rest
    smoothing_s: 0.25
    balance_directions: false # equal fit weight for raise/hold/lower samples (tried: worse val MAE)

specific: # thesis 3.2: deep model for one machine, architecture search + final training
  machine: L120H
  model_dir: data/specific # checkpoint (state_dict), chosen config, optuna study
  storage: null # optuna storage URL (e.g. postgresql://...); null: sqlite file in model_dir
  use_mechanical: true # the mechanical estimate (stage 04) as an extra input (thesis 5.1)
  width: 0.1 # width multiplier of every layer (thesis profile: 1.0, the thesis's widths)
  noise_std: 0.1 # jitter, scaled units (fraction of each feature's IQR)
  label_noise_fraction: 0.005 # jitter of the payload label, of full scale
  n_trials: 10 # optuna trials (random sampler + Hyperband pruner)
  search_epochs: 6 # Hyperband's maximum resource (epochs) per trial
  search_min_epochs: 1
  search_max_train_windows: 6000 # per search epoch
  epochs: 12 # final training, early stopping on validation
  patience: 4
  batch_size: 256
  learning_rate: 0.001 # used only if the search returns none
  max_train_windows: 16000 # per epoch (a fresh random subset each epoch)
  max_val_windows: 8000 # validate on at most this many jittered windows, evenly spaced (every log); null: all
  final_seeds: [0, 1]
  learning_targets: [absolute, residual] # lib.targets; the one of lowest validation MAE is kept
  scaling_fractions: [0.25, 0.5, 1.0] # shares of the training logs of the data-scaling study

transfer: # thesis 3.3: general model on the other machines, fine-tuned to the L120H
  transfer_dir: data/transfer # general.pt, finetuned.pt (the estimator the classifiers judge)
  general_variants: [original, wide] # thesis 3.3.1; chosen by validation MAE
  general_epochs: 12
  general_patience: 3
  general_max_train_windows: 12000
  finetune_variants: [all, four] # trainable layers (thesis 3.3.2; thesis profile adds five)
  payload_counts: [1, 4, 8] # distinct known payloads; all training payloads are always added
  sequence_fractions: [0.1, 1.0] # Figure 4.5b, of the windows at the best payload count
  finetune_epochs: 10 # fine-tuning and from-scratch runs of the curves
  finetune_patience: 3
  finetune_lr: 0.0005
  finetune_max_train_windows: 3000 # per epoch
  max_val_windows: 6000 # general model and fine-tuning: validation windows per epoch, evenly spaced; null: all
  curve_seeds: [0, 1, 2] # every curve point: mean and band over these
  batch_size: 256
  scaling_fractions: [0.25, 0.5, 1.0] # shares of the L120H training logs, fine-tuned model

classifiers: # thesis 3.4: reliability of the fine-tuned estimator's input windows
  classifiers_dir: data/classifiers # each classifier's decision per test window (gates.parquet, read by 08)
  tl_machine: L150H # the TL-CNN's second machine (its general classifier sees two machines)
  label_folds: 3 # cross-fitted labels for the classifiers' own training and validation logs
  label_epochs: 4 # fixed fine-tuning epochs of each label estimator
  label_max_train_windows: 6000
  cnn_width: 1.0 # the thesis's CNN widths (64/48/32)
  epochs: 10
  patience: 3
  batch_size: 256
  learning_rate: 0.001
  max_train_windows: 20000
  ae_epochs: 15
  tl_finetune_epochs: 4 # fine-tuning the general classifier to the target machine
  tl_finetune_lr: 0.0003

lifts: # beyond the thesis (08): per-lift weighing, physics-residual model, intervals, streaming
  lifts_dir: data/lifts # the residual ensemble (ensemble.pt, ensemble.onnx) and the weighed lifts
  member_seeds: [0, 1, 2] # one network per seed, for both architectures; the residual ones are the ensemble
  epochs: 8 # same budget for the thesis architecture and the residual model
  patience: 3
  batch_size: 256
  max_train_windows: 12000 # per epoch
  max_val_windows: 6000
  gate_half_width_fs: 0.01 # abstain when the 90 % interval reaches beyond +/- 1 % of full scale
  latency_samples: 2000 # samples of one test log timed per runtime (torch, onnxruntime)

universal: # beyond the thesis (09): leave one machine out over the fleet, adapted with two calibration lifts
  universal_dir: data/universal # every run's scores (runs.csv) and every test lift's weights (lifts.csv)
  seeds: [0, 1] # every model point: mean and sd over these (general model, adaptations, scratch)
  payload_counts: [1, 2, 4] # known payloads of the fine-tuning budgets (those below the target's training payloads)
  batch_size: 256
  general_epochs: 5 # the general model of the other machines, early-stopped on their validation logs
  general_patience: 2
  general_max_train_windows: 5000 # per epoch, pooled over the other machines
  general_max_val_windows: 3000
  finetune_epochs: 3 # every layer, warm-started from the general model with its own head
  finetune_patience: 2
  finetune_lr: 0.0005
  scratch_epochs: 6 # the target's own model from scratch on all its training logs
  max_train_windows: 1500 # per epoch, fine-tuning and from scratch
  max_val_windows: 1500 # the target's validation logs, fine-tuning and from scratch
  max_test_windows: 3000 # per-window scores: the target's test and held-out windows, evenly spaced
  trees_max_train_windows: 10000 # the trees reference: one option set, a seeded subset of the target's training windows
