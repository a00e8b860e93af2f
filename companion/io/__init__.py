"""The I/O edge: link transports (serial, UDP, TCP, files) used by both the companion and the
simulator bridge, the tlog recorder and the log readers for replay.
"""
