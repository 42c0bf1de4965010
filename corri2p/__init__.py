"""corri2p: image-to-point-cloud registration benchmark suite."""
__version__ = "0.1.0"
