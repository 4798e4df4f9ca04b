"""Device I/O behind small async interfaces, with real and simulated backends.

``drivers`` may use ``planning`` only for the station simulator's mechanics.
"""
