"""rcl_interfaces ParameterDescriptor of a node parameter from its default, range and choices."""
from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType


def parameter_descriptor(spec, read_only: bool) -> ParameterDescriptor:
    """``spec``: an object with ``name``, ``default``, ``description``, ``low`` / ``high``
    (None = no range) and ``choices`` (None or a tuple of strings; named in the descriptor's
    ``additional_constraints``).  The type follows the default (bool, int, float, else string)."""
    d = ParameterDescriptor(name=spec.name, description=spec.description, read_only=read_only)
    if isinstance(spec.default, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(spec.default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if spec.low is not None:
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=0)]
    elif isinstance(spec.default, float):
        d.type = ParameterType.PARAMETER_DOUBLE
        if spec.low is not None:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high),
                                                         step=0.0)]
    else:
        d.type = ParameterType.PARAMETER_STRING
        if spec.choices:
            d.additional_constraints = "one of: " + ", ".join(spec.choices)
    return d
