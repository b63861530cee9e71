"""The version of driveobs (written into the metadata of every result, e.g. by ``driveobs reproduce``)."""

__version__ = "0.1.0"

__all__ = ["__version__"]
