"""cbfsac: adaptive ZCBF safety filters with a SAC-tuned alpha for ground-robot navigation."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("cbfsac")
except PackageNotFoundError:  # running from a checkout that was never installed
    __version__ = "0.0.0+unknown"
