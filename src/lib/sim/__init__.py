"""The embedded data source: a physics-based fleet simulator that writes raw CAN logs.

Nothing after the ``decode`` stage imports this package (a test enforces it): every later
stage reads only decoded logs, so a user's own CAN logs replace the simulator unchanged.

``fleet`` (the eight machines) -> ``planning`` (per machine: payload levels, weighbridge
readings, seeds) -> ``scenarios`` (the scenario catalogue, built from ``operator``: lifts,
lever, engine, bucket tilt; ``terrain``: vehicle motion, BSS, incline, road; both on the
primitives of ``signals``) -> ``inputs`` (a session's ``SessionInputs``) -> ``dynamics`` (the
truth model) -> ``sensors`` (the thesis's sensor suite) -> ``encoding`` (the fleet's J1939 DBC
and frames; logs through ``lib.bus``), orchestrated by ``sessions``; ``checks`` measures the
simulator against the physics reference.
"""
