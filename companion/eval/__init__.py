"""Judging predictions as a navigator would (docs/design.md sec. 7b): scoring against the held-
order truth, reports and plots.
"""


class PlotsUnavailable(RuntimeError):
    """matplotlib is not installed (it is the optional extra ``marine-companion[plots]``)."""
