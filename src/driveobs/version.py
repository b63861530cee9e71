"""The version of driveobs (written into the metadata of every result, e.g. by ``driveobs reproduce``)."""

#: the package version (PEP 440)
__version__ = "0.1.0"

__all__ = ["__version__"]
