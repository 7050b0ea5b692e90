"""vilam-viz: ViLAM attention maps for social navigation, with replay, evaluation and Rerun logging."""

import atexit
import gc

__version__ = "0.1.0"

# Registered when any part of the package is first imported, before torch or Rerun, so it runs last
# at exit (after Rerun's own flush): the interpreter's final collection then skips every object
# alive by then instead of walking them all for memory the process gives back anyway (a one-frame
# replay's ~0.7 s CPU of 5.5 s, measured when the CLI registered it; a script building a worker's
# model stack, `benchmarks/startup.py`, ~0.4 s CPU).
atexit.register(gc.freeze)
