"""The telerehab service: FastAPI app, persistence, accounts, sessions, CLI."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("telerehab")
except PackageNotFoundError:  # running from a source tree without metadata
    __version__ = "0.0.0"
