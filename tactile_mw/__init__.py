"""tactile-mw: a YARP-style robot middleware over Zenoh."""

__version__ = "0.1.0"
