"""Errors of the coordinator package. Both are ValueErrors: bad input, named."""


class ConfigError(ValueError):
    """A planner configuration value is out of range; the message names the field."""


class InputError(ValueError):
    """An argument of Planner.step has the wrong shape or a non-finite value."""
