"""The simulation: integrators, environment (current, wind, waves), manoeuvres and scenarios, the
simulator itself and the held-order forks that predictions are judged against.
"""
