"""The embedded data source: a physics-based fleet simulator that writes raw CAN logs.

Nothing after the ``decode`` stage imports this package (a test enforces it): every later
stage reads only decoded logs, so a user's own CAN logs replace the simulator unchanged.

``fleet`` (the eight machines) -> ``scenarios`` (weighing-session plans: operator, vehicle and
terrain inputs) -> ``dynamics`` (the truth model) -> ``sensors`` (the thesis's sensor suite)
-> ``encoding`` (the fleet's J1939 DBC and frames; logs through ``lib.bus``), orchestrated by
``sessions``; ``checks`` measures the simulator against the physics reference.
"""
