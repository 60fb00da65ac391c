"""The sensor models' names and the length of one measurement, without numpy: what the bus
message Measurement checks (swarm.protocol), so that an agent process, which imports the
protocol, does not load numpy. The models' maths is swarm.measurement (which takes both
from here).

Pure leaf: no imports.
"""

MODELS = ("position", "range_bearing", "bearing")
_SIZES = {"position": 0, "range_bearing": 0, "bearing": -1}  # the size of z is dim + this


def measurement_size(model: str, dim: int) -> int:
    """The length of one measurement z of ``model`` in R^dim (a KeyError for an unknown
    model: the callers have checked it against MODELS)."""
    return dim + _SIZES[model]
