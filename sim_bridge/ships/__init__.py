"""Ship models the simulator can play, each checked against its published source: Fossen's
containership (MSS container.m, nonlinear 4-DOF) and its linear form (Lcontainer.m).
"""
