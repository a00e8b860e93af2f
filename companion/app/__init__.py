"""The programs: the live loop (`companion run`), replay, the demo, the command line and the one
validated configuration object.
"""
