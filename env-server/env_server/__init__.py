"""A Gymnasium-compatible environment server over HTTP/JSON (see protocol/PROTOCOL.md)."""

__version__ = "0.1.0"
PROTOCOL_VERSION = "1.1"  # protocol/CHANGELOG.md: what each version added
