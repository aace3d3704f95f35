"""vpbi: parametric studies of vehicle-pavement-bridge interaction."""

__version__ = "0.1.0"
