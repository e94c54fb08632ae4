# Each stage: `tools/stage <stage>` runs notebooks/NN_<stage>.ipynb with papermill (lib.stage,
# with the checkout's own .venv whatever is activated), parameters from params.yaml (declared
# below so DVC tracks them). Executed notebooks, HTML reports, figures, timings and results
# (reports/results/<stage>.json: everything a stage found) are cache: false outputs, never
# dependencies, except that the report stage reads the results; the metrics
# (reports/metrics/<stage>.json) hold each stage's few headline numbers (lib.headlines).
stages:
  simulate:
    cmd: tools/stage simulate
    deps:
      - notebooks/00_simulate.ipynb
      - src/lib/__init__.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/decode.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/paths.py
      - src/lib/segmentation.py
      - src/lib/sim/__init__.py
      - src/lib/sim/checks.py
      - src/lib/sim/dynamics.py
      - src/lib/sim/encoding.py
      - src/lib/sim/fleet.py
      - src/lib/sim/friction.py
      - src/lib/sim/inputs.py
      - src/lib/sim/kernel.py
      - src/lib/sim/operator.py
      - src/lib/sim/planning.py
      - src/lib/sim/scenarios.py
      - src/lib/sim/sensors.py
      - src/lib/sim/sessions.py
      - src/lib/sim/signals.py
      - src/lib/sim/terrain.py
      - src/lib/stage.py
      - src/lib/thesis.py
    params:
      - seed
      - cluster
      - simulate
    outs:
      - data/raw
      - data/truth
      - reports/executed/00_simulate.ipynb:
          cache: false
      - reports/00_simulate.html:
          cache: false
      - reports/figures/simulate:
          cache: false
      - reports/timing/simulate.json:
          cache: false
      - reports/results/simulate.json:
          cache: false
    metrics:
      - reports/metrics/simulate.json:
          cache: false

  decode:
    cmd: tools/stage decode
    deps:
      - notebooks/01_decode.ipynb
      - src/lib/__init__.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/decode.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/paths.py
      - src/lib/stage.py
      - ${decode.raw_dir}
    params:
      - cluster
      - decode
    outs:
      - data/decoded
      - reports/executed/01_decode.ipynb:
          cache: false
      - reports/01_decode.html:
          cache: false
      - reports/figures/decode:
          cache: false
      - reports/timing/decode.json:
          cache: false
      - reports/results/decode.json:
          cache: false
    metrics:
      - reports/metrics/decode.json:
          cache: false

  autocorrelation:
    cmd: tools/stage autocorrelation
    deps:
      - notebooks/02_autocorrelation.ipynb
      - src/lib/__init__.py
      - src/lib/autocorrelation.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/paths.py
      - src/lib/stage.py
      - src/lib/thesis.py
      - src/lib/verdicts.py
      - data/decoded
    params:
      - decode.rate_hz
      - windows.length
      - autocorrelation
    outs:
      - reports/executed/02_autocorrelation.ipynb:
          cache: false
      - reports/02_autocorrelation.html:
          cache: false
      - reports/figures/autocorrelation:
          cache: false
      - reports/timing/autocorrelation.json:
          cache: false
      - reports/results/autocorrelation.json:
          cache: false
    metrics:
      - reports/metrics/autocorrelation.json:
          cache: false

  feature_importance:
    cmd: tools/stage feature_importance
    deps:
      - notebooks/03_feature_importance.ipynb
      - src/lib/__init__.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/importance.py
      - src/lib/manifest.py
      - src/lib/models.py
      - src/lib/paths.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/thesis.py
      - src/lib/training.py
      - src/lib/verdicts.py
      - data/decoded
    params:
      - seed
      - threads
      - features
      - windows
      - split
      - feature_importance
    outs:
      - reports/executed/03_feature_importance.ipynb:
          cache: false
      - reports/03_feature_importance.html:
          cache: false
      - reports/figures/feature_importance:
          cache: false
      - reports/timing/feature_importance.json:
          cache: false
      - reports/results/feature_importance.json:
          cache: false
    metrics:
      - reports/metrics/feature_importance.json:
          cache: false

  mechanical:
    cmd: tools/stage mechanical
    deps:
      - notebooks/04_mechanical.ipynb
      - src/lib/__init__.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/mechanics.py
      - src/lib/mechanics_v2.py
      - src/lib/metrics.py
      - src/lib/paths.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/thesis.py
      - src/lib/verdicts.py
      - data/decoded
    params:
      - seed
      - features
      - windows
      - split
      - decode.rate_hz
      - mechanical
    outs:
      - ${mechanical.estimates_dir}
      - reports/executed/04_mechanical.ipynb:
          cache: false
      - reports/04_mechanical.html:
          cache: false
      - reports/figures/mechanical:
          cache: false
      - reports/timing/mechanical.json:
          cache: false
      - reports/results/mechanical.json:
          cache: false
    metrics:
      - reports/metrics/mechanical.json:
          cache: false

  specific:
    cmd: tools/stage specific
    deps:
      - notebooks/05_specific.ipynb
      - src/lib/__init__.py
      - src/lib/artifacts.py
      - src/lib/baselines.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/evaluation.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/mechanics.py
      - src/lib/metrics.py
      - src/lib/models.py
      - src/lib/paths.py
      - src/lib/protocols/__init__.py
      - src/lib/protocols/specific.py
      - src/lib/search.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/targets.py
      - src/lib/thesis.py
      - src/lib/training.py
      - src/lib/verdicts.py
      - src/lib/window_policy.py
      - data/decoded
      - ${mechanical.estimates_dir}
    params:
      - seed
      - threads
      - features
      - windows
      - split
      - mechanical.estimates_dir
      - specific
    outs:
      - ${specific.model_dir}
      - reports/executed/05_specific.ipynb:
          cache: false
      - reports/05_specific.html:
          cache: false
      - reports/figures/specific:
          cache: false
      - reports/timing/specific.json:
          cache: false
      - reports/results/specific.json:
          cache: false
    metrics:
      - reports/metrics/specific.json:
          cache: false

  transfer:
    cmd: tools/stage transfer
    deps:
      - notebooks/06_transfer.ipynb
      - src/lib/__init__.py
      - src/lib/artifacts.py
      - src/lib/baselines.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/evaluation.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/mechanics.py
      - src/lib/metrics.py
      - src/lib/models.py
      - src/lib/paths.py
      - src/lib/protocols/__init__.py
      - src/lib/protocols/transfer.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/targets.py
      - src/lib/thesis.py
      - src/lib/training.py
      - src/lib/verdicts.py
      - src/lib/window_policy.py
      - data/decoded
      - ${mechanical.estimates_dir}
      - ${specific.model_dir}/config.json
    params:
      - seed
      - threads
      - features
      - windows
      - split
      - mechanical.estimates_dir
      - specific.machine
      - specific.model_dir
      - specific.noise_std
      - specific.label_noise_fraction
      - transfer
    outs:
      - ${transfer.transfer_dir}
      - reports/executed/06_transfer.ipynb:
          cache: false
      - reports/06_transfer.html:
          cache: false
      - reports/figures/transfer:
          cache: false
      - reports/timing/transfer.json:
          cache: false
      - reports/results/transfer.json:
          cache: false
    metrics:
      - reports/metrics/transfer.json:
          cache: false
    plots:
      - reports/plots/transfer_payloads.csv:
          cache: false
      - reports/plots/transfer_sequences.csv:
          cache: false

  classifiers:
    cmd: tools/stage classifiers
    deps:
      - notebooks/07_classifiers.ipynb
      - src/lib/__init__.py
      - src/lib/artifacts.py
      - src/lib/baselines.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/evaluation.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/manifest.py
      - src/lib/mechanics.py
      - src/lib/metrics.py
      - src/lib/models.py
      - src/lib/paths.py
      - src/lib/protocols/__init__.py
      - src/lib/protocols/classifiers.py
      - src/lib/reliability.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/targets.py
      - src/lib/thesis.py
      - src/lib/training.py
      - src/lib/verdicts.py
      - src/lib/window_policy.py
      - data/decoded
      - ${mechanical.estimates_dir}
      - ${transfer.transfer_dir}
    params:
      - seed
      - threads
      - features
      - windows
      - split
      - mechanical.estimates_dir
      - specific.machine
      - transfer.transfer_dir
      - transfer.finetune_lr
      - classifiers
    outs:
      - ${classifiers.classifiers_dir}
      - reports/executed/07_classifiers.ipynb:
          cache: false
      - reports/07_classifiers.html:
          cache: false
      - reports/figures/classifiers:
          cache: false
      - reports/timing/classifiers.json:
          cache: false
      - reports/results/classifiers.json:
          cache: false
    metrics:
      - reports/metrics/classifiers.json:
          cache: false

  lifts: # beyond the thesis: the estimator a site would run, weighed per lift
    cmd: tools/stage lifts
    deps:
      - notebooks/08_lifts.ipynb
      - src/lib/__init__.py
      - src/lib/artifacts.py
      - src/lib/baselines.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/evaluation.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/lifts.py
      - src/lib/manifest.py
      - src/lib/mechanics.py
      - src/lib/metrics.py
      - src/lib/models.py
      - src/lib/online_mechanics.py
      - src/lib/onnx_export.py
      - src/lib/paths.py
      - src/lib/protocols/__init__.py
      - src/lib/protocols/classifiers.py
      - src/lib/protocols/lifts.py
      - src/lib/protocols/specific.py
      - src/lib/reliability.py
      - src/lib/search.py
      - src/lib/segmentation.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/streaming.py
      - src/lib/targets.py
      - src/lib/thesis.py
      - src/lib/training.py
      - src/lib/uncertainty.py
      - src/lib/verdicts.py
      - src/lib/window_policy.py
      - data/decoded
      - ${mechanical.estimates_dir}
      - ${specific.model_dir}/model.pt
      - ${specific.model_dir}/config.json
      - ${transfer.transfer_dir}/finetuned.pt
      - ${classifiers.classifiers_dir} # the classifier gates, compared with the interval gate
    params:
      - seed
      - threads
      - features
      - windows
      - split
      - decode.rate_hz
      - mechanical.estimates_dir
      - mechanical.process_fraction_per_sqrt_s
      - mechanical.min_measurement_fraction
      - mechanical.gate_sigma
      - specific.machine
      - specific.model_dir
      - specific.noise_std
      - specific.label_noise_fraction
      - transfer.transfer_dir
      - classifiers.classifiers_dir
      - lifts
    outs:
      - ${lifts.lifts_dir}
      - reports/executed/08_lifts.ipynb:
          cache: false
      - reports/08_lifts.html:
          cache: false
      - reports/figures/lifts:
          cache: false
      - reports/timing/lifts.json:
          cache: false
      - reports/results/lifts.json:
          cache: false
    metrics:
      - reports/metrics/lifts.json:
          cache: false

  universal: # beyond the thesis: leave one machine out over the fleet, adapted with two calibration lifts
    cmd: tools/stage universal
    deps:
      - notebooks/09_universal.ipynb
      - src/lib/__init__.py
      - src/lib/artifacts.py
      - src/lib/baselines.py
      - src/lib/bus.py
      - src/lib/cluster.py
      - src/lib/datasets.py
      - src/lib/decode.py
      - src/lib/evaluation.py
      - src/lib/figures.py
      - src/lib/headlines.py
      - src/lib/lifts.py
      - src/lib/manifest.py
      - src/lib/mechanics.py
      - src/lib/metrics.py
      - src/lib/models.py
      - src/lib/online_mechanics.py
      - src/lib/onnx_export.py
      - src/lib/paths.py
      - src/lib/protocols/__init__.py
      - src/lib/protocols/classifiers.py
      - src/lib/protocols/lifts.py
      - src/lib/protocols/specific.py
      - src/lib/protocols/universal.py
      - src/lib/relative_inputs.py
      - src/lib/reliability.py
      - src/lib/search.py
      - src/lib/segmentation.py
      - src/lib/splits.py
      - src/lib/stage.py
      - src/lib/streaming.py
      - src/lib/targets.py
      - src/lib/thesis.py
      - src/lib/training.py
      - src/lib/uncertainty.py
      - src/lib/verdicts.py
      - src/lib/window_policy.py
      - data/decoded
      - ${mechanical.estimates_dir}
      - ${specific.model_dir}/config.json
    params:
      - seed
      - threads
      - features
      - windows
      - split
      - decode.rate_hz
      - mechanical.estimates_dir
      - mechanical.process_fraction_per_sqrt_s
      - mechanical.min_measurement_fraction
      - mechanical.gate_sigma
      - specific.model_dir
      - specific.noise_std
      - specific.label_noise_fraction
      - universal
    outs:
      - ${universal.universal_dir}
      - reports/executed/09_universal.ipynb:
          cache: false
      - reports/09_universal.html:
          cache: false
      - reports/figures/universal:
          cache: false
      - reports/timing/universal.json:
          cache: false
      - reports/results/universal.json:
          cache: false
    metrics:
      - reports/metrics/universal.json:
          cache: false

  report: # reads the other stages' results, timings and figures (never their notebooks or HTML)
    cmd: tools/stage report
    deps:
      - notebooks/10_report.ipynb
      - src/lib/__init__.py
      - src/lib/draws.py
      - src/lib/headlines.py
      - src/lib/lifts.py
      - src/lib/paths.py
      - src/lib/report.py
      - src/lib/stage.py
      - src/lib/thesis.py
      - reports/results/simulate.json
      - reports/results/decode.json
      - reports/results/autocorrelation.json
      - reports/results/feature_importance.json
      - reports/results/mechanical.json
      - reports/results/specific.json
      - reports/results/transfer.json
      - reports/results/classifiers.json
      - reports/results/lifts.json
      - reports/results/universal.json
      - reports/figures/simulate
      - reports/figures/decode
      - reports/figures/autocorrelation
      - reports/figures/feature_importance
      - reports/figures/mechanical
      - reports/figures/specific
      - reports/figures/transfer
      - reports/figures/classifiers
      - reports/figures/lifts
      - reports/figures/universal
      - reports/draws # other fleet draws' results (python -m lib.draws run --seed N)
    params: # windows, requested hours: the page's "scale of this run" (overrides: via simulate)
      - profile
      - seed
      - windows
      - simulate.hours_per_machine
    outs:
      - reports/index.html:
          cache: false
      - reports/executed/10_report.ipynb:
          cache: false
      - reports/10_report.html:
          cache: false
      - reports/timing/report.json:
          cache: false
      - reports/results/report.json:
          cache: false
    metrics:
      - reports/metrics/report.json:
          cache: false

plots: # `make plots`: `dvc plots show` on the offline page tools/plots_template.html
  # Data series: the fine-tuning curves of Figure 4.5 (mean over curve seeds). Only the columns
  # every profile writes: a column a run lacks blanks the whole plot (the thesis profile's
  # "five" variant is in its figure_4_5a.png below).
  - figure_4_5a:
      template: linear
      title: "Figure 4.5a: L120H test MAE [kg] against distinct known payloads"
      x: n_unique_payloads
      y:
        reports/plots/transfer_payloads.csv: [all, four, scratch]
  - figure_4_5b:
      template: linear
      title: "Figure 4.5b: L120H test MAE [kg] against training sequences (best fine-tuning variant vs from scratch)"
      x: n_sequences
      y:
        reports/plots/transfer_sequences.csv: [fine_tuned, scratch]
  # Images: every stage's PNG figures, Figure 4.5 and the specific model's learning curves
  # (specific/learning_curves.png; no data file of them exists) included.
  - reports/figures/simulate
  - reports/figures/decode
  - reports/figures/autocorrelation
  - reports/figures/feature_importance
  - reports/figures/mechanical
  - reports/figures/specific
  - reports/figures/transfer
  - reports/figures/classifiers
  - reports/figures/lifts
  - reports/figures/universal
