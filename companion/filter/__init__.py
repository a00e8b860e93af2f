"""State estimation before identification: the Kalman pre-filter (validate, gate, rates without
lag, resample to the estimator grid), the no-Doppler sideslip/current observer and the current
estimator (docs/design.md sec. 6).
"""
