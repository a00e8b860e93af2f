"""Core records and helpers every layer shares: units and angle wrapping, the flat-earth local
frame, timestamped measurements, the ShipState record, per-source health counters, the MAVLink
dialect and the companion's ids, the typed events. Depends on nothing else in the package.
"""
