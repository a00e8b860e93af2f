"""Open-loop path and max-roll prediction from the identified model, with the constant-turn-rate
and dead-reckoning fallbacks (docs/design.md sec. 7).
"""
