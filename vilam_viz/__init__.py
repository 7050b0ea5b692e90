"""vilam-viz: ViLAM attention maps for social navigation, with replay, evaluation and Rerun logging."""

__version__ = "0.1.0"
