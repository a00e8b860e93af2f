"""Online identification: extended least squares per output (docs/design.md sec. 5) and the
identifier that runs the steering and speed models on the pre-filtered states.
"""
