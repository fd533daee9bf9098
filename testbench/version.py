"""The package's version (as pyproject.toml gives it), in a module of its own: the modules that
write it into logs import it from here, not from the package, whose ``__init__`` imports them."""

__version__ = "0.1.0"
