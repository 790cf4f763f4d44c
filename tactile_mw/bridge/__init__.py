"""Bridges between tactile-mw ports and other middlewares (``tmw bridge ...``)."""
