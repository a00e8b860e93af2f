"""The processing chain as one sans-I/O object (inputs -> filter -> ident -> predict) returning
typed events, and the sinks that turn those events into advisory messages and files. Live,
replay and demo all drive this one path.
"""
