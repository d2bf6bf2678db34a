"""CAMON runtime: cooperative multi-robot object navigation over Zenoh."""

__version__ = "0.1.0"
