# Thesis profile: the thesis's scale (about 2 h of logs per machine, full model widths,
# stride 1). Meant for a machine with a GPU and many cores; hours of CPU time otherwise.
windows:
  stride: 1
simulate:
  hours_per_machine: 2.0
  hours_overrides: {L120H: 3.0}
  session_s: [180.0, 600.0]
  n_payloads: 14
  n_payloads_overrides: {L120H: 16}
  workers: 8
  step_hz: 1000.0
