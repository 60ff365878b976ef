"""Exceptions that the command line turns into a clear message and exit status 2."""


class HydromodalError(Exception):
    """Base class: bad input refused before anything moves."""


class ConfigError(HydromodalError):
    """A configuration file or value breaks a documented limit."""


class InputError(HydromodalError):
    """A command-line or API argument breaks a documented limit."""


class RigError(HydromodalError):
    """The rig cannot open or arm (device missing, sensor out of range, E-stop pressed)."""
